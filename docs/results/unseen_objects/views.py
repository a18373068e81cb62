"""views.png: the target meshes seen from the side at azimuths 0, 90, 180 and 270 degrees (one row each),
to show what their prints leave of their shapes' symmetries.

    python docs/results/unseen_objects/views.py MESHES docs/results/unseen_objects/views.png
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from cov2pose.data.synthetic.objects import load_mesh_file
from cov2pose.render import Instance, Light, Renderer, default_intrinsics

TARGETS = ("cereal", "can")
SIDE = 240


def side_views(mesh_path: Path) -> np.ndarray:
    """One row of four side views, the model's +z up."""
    model = load_mesh_file(mesh_path)
    renderer = Renderer(SIDE, SIDE)
    renderer.add_mesh("target", model.mesh)
    K = default_intrinsics(SIDE, SIDE)
    distance = 1.6 * float(np.ptp(model.mesh.vertices, axis=0).max())  # every side view fits the tile
    tilt = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # model +z to the image's up
    row = []
    for azimuth in (0, 90, 180, 270):
        R = tilt @ Rotation.from_euler("z", azimuth, degrees=True).as_matrix()
        result = renderer.render([Instance("target", R, np.array([0.0, 0.0, distance]))], K, Light())
        row.append(result.rgb[..., ::-1])
    return np.hstack(row)


def main(meshes: Path, out: Path) -> None:
    rows = [side_views(meshes / name / f"{name}.obj") for name in TARGETS]
    cv2.imwrite(str(out), np.vstack(rows))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
