"""SPEED+ (Park et al., 2022): spacecraft pose estimation, synthetic / lightbox / sunlamp domains.

Layout::

    ROOT/camera.json                         cameraMatrix (3x3) and distCoeffs, or fx, fy [m],
                                             ppx, ppy [m/px], ccx, ccy [px], Nu, Nv
    ROOT/synthetic/train.json, validation.json, images/
    ROOT/lightbox/test.json, images/         ROOT/sunlamp/test.json, images/

Each label file is a list of ``{"filename", "q_vbs2tango_true" (w, x, y, z), "r_Vo2To_vbs_true" (m)}``.
Following SPEED's ``project()`` (points in the camera frame = dcm(q)^T x_body + r, dcm being the
direction-cosine matrix of q), the object-to-camera rotation is the ordinary (Hamilton) rotation matrix of q
and ``t`` is ``r_Vo2To_vbs_true``. Samples therefore follow the BOP layout with ``t`` in metres, plus ``"q"``
and ``"dist_coeffs"``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cov2pose.data.base import PoseSampleDataset, whole_image_sample
from cov2pose.data.bop_io import load_json
from cov2pose.data.checks import intrinsics_problem, translation_problem

SPLITS = {
    "synthetic/train": ("synthetic", "train.json"),
    "synthetic/validation": ("synthetic", "validation.json"),
    "lightbox/test": ("lightbox", "test.json"),
    "sunlamp/test": ("sunlamp", "test.json"),
}


def load_speedplus_camera(root: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(K (3, 3), distortion coefficients (5,)) from ``ROOT/camera.json``."""
    path = Path(root) / "camera.json"
    cam = load_json(path, "cameraMatrix and distCoeffs, or fx, fy, ppx, ppy, ccx, ccy")
    try:
        if "cameraMatrix" in cam:
            K = np.asarray(cam["cameraMatrix"], dtype=np.float64).reshape(3, 3)
        else:
            K = np.array(
                [
                    [cam["fx"] / cam["ppx"], 0.0, cam["ccx"]],
                    [0.0, cam["fy"] / cam["ppy"], cam["ccy"]],
                    [0.0, 0.0, 1.0],
                ]
            )
        dist = np.asarray(cam.get("distCoeffs", np.zeros(5)), dtype=np.float64).reshape(-1)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"{path}: {exc!r}; expected 'cameraMatrix' (3x3) or 'fx', 'fy' (m), 'ppx', 'ppy' (m/px), "
            "'ccx', 'ccy'"
        ) from None
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
        raise ValueError(f"{path}: camera parameters contain non-finite numbers")
    problem = intrinsics_problem(K)
    if problem is not None:
        raise ValueError(f"{path}: camera matrix {K.tolist()}: {problem}")
    return K, dist


@dataclass(frozen=True)
class SpeedRecord:
    image_path: Path
    q: np.ndarray  # (4,) w, x, y, z
    r: np.ndarray  # (3,) m


def read_speedplus_labels(path: str | os.PathLike, images_dir: str | os.PathLike) -> list[SpeedRecord]:
    """Parse one SPEED+ label file into records whose image paths are ``images_dir / filename``."""
    path, images_dir = Path(path), Path(images_dir)
    expected = "a list of {filename, q_vbs2tango_true (4), r_Vo2To_vbs_true (3)}"
    content = load_json(path, expected)
    if not isinstance(content, list) or not content:
        raise ValueError(f"{path}: expected {expected} (non-empty)")
    records = []
    for i, entry in enumerate(content):
        try:
            name = entry["filename"]
            q = np.asarray(entry["q_vbs2tango_true"], dtype=np.float64).reshape(4)
            r = np.asarray(entry["r_Vo2To_vbs_true"], dtype=np.float64).reshape(3)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(r))) or np.linalg.norm(q) < 1e-9:
                raise ValueError("non-finite pose or zero quaternion")
            problem = translation_problem(r)
            if problem is not None:
                raise ValueError(f"r_Vo2To_vbs_true = {r.tolist()}: {problem}")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: entry {i}: {exc!r}; expected {expected}") from None
        records.append(SpeedRecord(images_dir / name, q / np.linalg.norm(q), r))
    return records


class SpeedPlusDataset(PoseSampleDataset):
    """One SPEED+ split: ``"synthetic/train"``, ``"synthetic/validation"``, ``"lightbox/test"`` or
    ``"sunlamp/test"``. ``skip_bad`` drops unreadable or missing images and counts them."""

    def __init__(
        self,
        root: str | os.PathLike,
        split: str = "synthetic/train",
        transform: Callable[[dict], dict] | None = None,
        skip_bad: bool = False,
    ):
        super().__init__(transform=transform, skip_bad=skip_bad)
        if split not in SPLITS:
            raise ValueError(f"split={split!r}: expected one of {sorted(SPLITS)}")
        self.root = Path(root)
        self.split = split
        self.K, self.dist_coeffs = load_speedplus_camera(self.root)
        domain, label_file = SPLITS[split]
        records = read_speedplus_labels(self.root / domain / label_file, self.root / domain / "images")
        self._keep_listed(records, f"{domain}/{label_file}", self.root, split)

    def _load(self, record: SpeedRecord) -> dict:
        R = Rotation.from_quat(record.q, scalar_first=True).as_matrix()
        extra = {"q": record.q.astype(np.float32), "dist_coeffs": self.dist_coeffs.astype(np.float32)}
        return whole_image_sample(record.image_path, R, record.r, self.K, 0, 1, **extra)

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Object-to-camera rotations (M, 3, 3) and translations (M, 3) in m, without reading images."""
        R = Rotation.from_quat(np.stack([r.q for r in self._records]), scalar_first=True).as_matrix()
        return R, np.stack([r.r for r in self._records])
