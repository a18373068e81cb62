"""Cambridge Landmarks (Kendall et al., PoseNet, ICCV'15): absolute camera pose regression.

A scene folder (e.g. ``KingsCollege/``) holds ``dataset_train.txt`` and ``dataset_test.txt``: three header
lines, then rows ``seqN/frameXXXXX.png x y z w p q r``.

Convention (PoseNet's, inherited from the VisualSFM reconstruction): ``(x, y, z)`` is the camera centre in the
world frame, metres; ``(w, p, q, r)`` is the scalar-first unit quaternion of the world-to-camera rotation R,
so that ``x_cam = R (x_world - c)``.

Samples follow the shared layout with the world as the "object": ``R`` is the world-to-camera rotation and
``t = -R c`` the world-to-camera translation (metres), so ``x_cam = R x_world + t`` exactly as for BOP; the
camera centre c that PoseNet scores is ``"position"`` (= -R^T t), and ``"q"`` is (w, p, q, r). The text files
carry no intrinsics: ``K`` is the one passed as ``intrinsics`` or, when unknown, all zeros (never NaN).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cov2pose.data.base import PoseSampleDataset, whole_image_sample
from cov2pose.data.checks import intrinsics_problem

HEADER_LINES = 3


@dataclass(frozen=True)
class CameraRecord:
    image_path: Path
    position: np.ndarray  # (3,) camera centre, world frame, m
    quaternion: np.ndarray  # (4,) w, x, y, z of the world-to-camera rotation (unit, w >= 0)


def read_cambridge_split(path: str | os.PathLike) -> list[CameraRecord]:
    """Parse ``dataset_train.txt`` / ``dataset_test.txt``; image paths are resolved against its folder."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found; expected a Cambridge Landmarks dataset_<split>.txt")
    records = []
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    if len(lines) < HEADER_LINES:
        raise ValueError(f"{path}: {len(lines)} lines; expected {HEADER_LINES} header lines then pose rows")
    for line_no, line in enumerate(lines[HEADER_LINES:], start=HEADER_LINES + 1):
        fields = line.split()
        if not fields:
            continue
        try:
            if len(fields) != 8:
                raise ValueError(f"{len(fields)} fields")
            values = np.array(fields[1:], dtype=np.float64)
            if not np.all(np.isfinite(values)):
                raise ValueError("non-finite numbers")
            q = values[3:]
            norm = np.linalg.norm(q)
            if norm < 1e-9:
                raise ValueError("zero quaternion")
        except ValueError as exc:
            raise ValueError(
                f"{path}:{line_no}: {exc}; expected 'seqN/frameXXXXX.png x y z w p q r' (position in m, "
                "scalar-first quaternion)"
            ) from None
        q = q / norm
        records.append(CameraRecord(path.parent / fields[0], values[:3], q if q[0] >= 0 else -q))
    if not records:
        raise ValueError(f"{path}: no pose rows after the {HEADER_LINES} header lines")
    return records


class CambridgeLandmarksDataset(PoseSampleDataset):
    """One Cambridge Landmarks scene, ``split`` ``"train"`` or ``"test"`` (``dataset_<split>.txt``).

    ``intrinsics``: optional (3, 3) K of the original images; unknown -> zeros. ``skip_bad`` drops unreadable
    or missing images and counts them (see :class:`~cov2pose.data.base.PoseSampleDataset`).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        split: str = "train",
        transform: Callable[[dict], dict] | None = None,
        skip_bad: bool = False,
        intrinsics: np.ndarray | None = None,
    ):
        super().__init__(transform=transform, skip_bad=skip_bad)
        if split not in ("train", "test"):
            raise ValueError(f"split={split!r}: expected 'train' or 'test'")
        self.root = Path(root)
        self.split = split
        if intrinsics is None:
            self.K = np.zeros((3, 3))
        else:
            self.K = np.asarray(intrinsics, dtype=np.float64)
            problem = intrinsics_problem(self.K)
            if problem is not None:
                raise ValueError(
                    f"intrinsics: {problem}; expected the (3, 3) pinhole K of the original images"
                )
        records = read_cambridge_split(self.root / f"dataset_{split}.txt")
        self._keep_listed(records, f"dataset_{split}.txt", self.root, split)

    def _load(self, record: CameraRecord) -> dict:
        R = Rotation.from_quat(record.quaternion, scalar_first=True).as_matrix()
        seq = record.image_path.parent.name
        scene_id = int(seq[3:]) if seq.startswith("seq") and seq[3:].isdigit() else 0
        extra = {"q": record.quaternion.astype(np.float32), "position": record.position.astype(np.float32)}
        return whole_image_sample(record.image_path, R, -R @ record.position, self.K, scene_id, 0, **extra)

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World-to-camera rotations (M, 3, 3) and translations t = -R c (M, 3), without reading images."""
        quaternions = np.stack([r.quaternion for r in self._records])
        R = Rotation.from_quat(quaternions, scalar_first=True).as_matrix()
        c = np.stack([r.position for r in self._records])
        return R, -np.einsum("nij,nj->ni", R, c)
