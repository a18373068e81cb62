"""Readers for the files of a BOP dataset (bop_toolkit ``docs/bop_datasets_format.md``), without torch.

Layout read here::

    ROOT/models[_eval]/models_info.json, obj_XXXXXX.ply
    ROOT/test_targets_bop19.json
    ROOT/SPLIT/SCENE/scene_gt.json, scene_camera.json, scene_gt_info.json, rgb|gray/IM.png|jpg,
                     mask/IM_GT.png, mask_visib/IM_GT.png, [depth/IM.png]

Units are BOP's: millimetres; rotations are object-to-camera (``x_cam = R x_obj + t``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeGuard

import numpy as np

from cov2pose.data.checks import intrinsics_problem, rotation_problem, translation_problem

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")


class BOPFormatError(ValueError):
    """A BOP file exists but does not hold what the format prescribes (a key, a shape, matching ids)."""


def load_json(path: str | os.PathLike, expected: str):
    """Parse a JSON file; a missing or malformed file raises an error naming ``path`` and ``expected``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found; expected {expected}")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BOPFormatError(f"{path}: not valid JSON ({exc}); expected {expected}") from exc


def _int_keyed(content, path: Path, expected: str) -> dict[int, object]:
    if not isinstance(content, dict):
        raise BOPFormatError(f"{path}: expected a JSON object ({expected}), got {type(content).__name__}")
    out = {}
    for key, value in content.items():
        try:
            out[int(key)] = value
        except ValueError:
            raise BOPFormatError(f"{path}: key {key!r} is not an integer id; expected {expected}") from None
    return out


def _is_number(value) -> TypeGuard[int | float]:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _numbers(entry: dict, key: str, count: int, path: Path, where: str, meaning: str) -> np.ndarray:
    if not isinstance(entry, dict) or key not in entry:
        raise BOPFormatError(f"{path}: {where}: missing key '{key}' (expected {count} numbers: {meaning})")
    raw = entry[key]
    items = raw if isinstance(raw, list) else [raw]
    if not all(_is_number(x) for x in items):  # JSON true / "1" / nested lists are not numbers
        raise BOPFormatError(f"{path}: {where}: '{key}' is not numeric (expected {count} numbers: {meaning})")
    values = np.asarray(items, dtype=np.float64).reshape(-1)
    if values.size != count or not np.all(np.isfinite(values)):
        raise BOPFormatError(
            f"{path}: {where}: '{key}' has {values.size} values"
            f"{'' if np.all(np.isfinite(values)) else ' (non-finite)'}"
            f", expected {count} finite numbers: {meaning}"
        )
    return values


def _integer(entry, key: str, path: Path, where: str, minimum: int = 0) -> int:
    """``entry[key]`` as an int >= ``minimum`` (an integral JSON number), else BOPFormatError naming it."""
    value = entry.get(key) if isinstance(entry, dict) else None
    if not isinstance(entry, dict) or key not in entry:
        raise BOPFormatError(f"{path}: {where}: missing key '{key}' (expected an integer)")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise BOPFormatError(f"{path}: {where}: '{key}' = {value!r}; expected an integer")
    if value != int(value) or value < minimum:
        raise BOPFormatError(f"{path}: {where}: '{key}' = {value!r}; expected an integer >= {minimum}")
    return int(value)


# ---------------------------------------------------------------- models


def check_complete(root: str | os.PathLike) -> None:
    """A dataset that ``cov2pose synth`` wrote is complete once it holds ``dataset_info.json`` (written
    last); without it the dataset is refused by name. Other datasets (real BOP ones) are not asked."""
    from cov2pose._files import marker_command

    root = Path(root)
    if marker_command(root) == "synth" and not (root / "dataset_info.json").is_file():
        raise BOPFormatError(
            f"{root}: an incomplete dataset of `cov2pose synth` (no dataset_info.json, which it writes last: "
            "the run was interrupted); run synth again with --overwrite"
        )


def find_models_dir(root: str | os.PathLike, prefer_eval: bool = False) -> Path:
    """``ROOT/models`` or ``ROOT/models_eval`` (the latter first when ``prefer_eval``), whichever exists."""
    root = Path(root)
    check_complete(root)
    names = ("models_eval", "models") if prefer_eval else ("models", "models_eval")
    for name in names:
        if (root / name).is_dir():
            return root / name
    raise FileNotFoundError(f"{root}: no models/ or models_eval/ folder; expected a BOP dataset root")


_BOX_KEYS = ("min_x", "min_y", "min_z", "size_x", "size_y", "size_z")


def load_models_info(root: str | os.PathLike, models_dir: str | os.PathLike | None = None) -> dict[int, dict]:
    """``models_info.json`` as ``{obj_id: info}``; every entry must have a positive ``diameter`` (mm).

    ``models_dir`` overrides the folder (default: ``ROOT/models``, else ``ROOT/models_eval``).
    """
    folder = Path(models_dir) if models_dir is not None else find_models_dir(root)
    path = folder / "models_info.json"
    expected = "{obj_id: {diameter, min_x.., size_x.., [symmetries_discrete], [symmetries_continuous]}}"
    info: dict[int, dict] = {}
    for obj_id, entry in _int_keyed(load_json(path, expected), path, expected).items():
        diameter = entry.get("diameter") if isinstance(entry, dict) else None
        if (
            not isinstance(entry, dict)
            or not _is_number(diameter)
            or not np.isfinite(diameter)
            or diameter <= 0
        ):
            raise BOPFormatError(
                f"{path}: object {obj_id}: expected a positive number 'diameter' (mm), got {diameter!r}"
            )
        for key in _BOX_KEYS:
            value = entry.get(key)
            if key in entry and not (_is_number(value) and np.isfinite(value)):
                raise BOPFormatError(
                    f"{path}: object {obj_id}: expected a finite number '{key}' (mm), got {value!r}"
                )
        _check_symmetries(entry, path, f"object {obj_id}")
        info[obj_id] = entry
    return info


def _check_symmetries(entry: dict, path: Path, where: str) -> None:
    """BOP's symmetries: discrete ones as 16 numbers (a row-major 4x4 transform), continuous ones as
    {axis (3), offset (3)}."""
    discrete, continuous = entry.get("symmetries_discrete", []), entry.get("symmetries_continuous", [])
    meaning = "a list of 16 numbers (row-major 4x4 transforms)"
    if not isinstance(discrete, list):
        raise BOPFormatError(f"{path}: {where}: expected 'symmetries_discrete' as {meaning}")
    for i, transform in enumerate(discrete):
        _numbers(
            {"t": transform}, "t", 16, path, f"{where}, symmetries_discrete {i}", "a row-major 4x4 transform"
        )
    if not isinstance(continuous, list):
        raise BOPFormatError(
            f"{path}: {where}: expected 'symmetries_continuous' as a list of {{axis, offset}}"
        )
    for i, symmetry in enumerate(continuous):
        for key in ("axis", "offset"):
            _numbers(symmetry, key, 3, path, f"{where}, symmetries_continuous {i}", f"the symmetry's {key}")


def load_model_points(
    root: str | os.PathLike, obj_id: int, models_dir: str | os.PathLike | None = None
) -> np.ndarray:
    """Vertices of ``obj_XXXXXX.ply`` as a (P, 3) float64 array in mm.

    Defaults to ``models_eval`` (bop_toolkit computes pose errors on those resampled models), else ``models``.
    """
    import trimesh  # heavy: only when a model is actually read

    folder = Path(models_dir) if models_dir is not None else find_models_dir(root, prefer_eval=True)
    path = folder / f"obj_{int(obj_id):06d}.ply"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found; expected the PLY model of object {obj_id}")
    try:
        geometry = trimesh.load(path, process=False, force="mesh")
        if not isinstance(geometry, (trimesh.Trimesh, trimesh.PointCloud)):
            raise TypeError(f"got a {type(geometry).__name__}")
        points = np.asarray(geometry.vertices, dtype=np.float64)
        faces = len(getattr(geometry, "faces", ()))
    except Exception as exc:  # trimesh raises many types for broken files
        raise BOPFormatError(f"{path}: cannot read PLY vertices ({exc})") from exc
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise BOPFormatError(f"{path}: expected at least one 3D vertex, got an array of shape {points.shape}")
    declared = _ply_element_counts(path)
    # trimesh reads what is there: a truncated body gives fewer vertices, or fewer faces (quads become two)
    if declared.get("vertex", len(points)) != len(points) or declared.get("face", 0) > faces:
        raise BOPFormatError(
            f"{path}: the header declares {declared.get('vertex')} vertices and {declared.get('face', 0)} "
            f"faces but {len(points)} and {faces} were read (a truncated file?)"
        )
    if not np.isfinite(points).all():
        bad = int((~np.isfinite(points)).any(axis=1).sum())
        raise BOPFormatError(f"{path}: {bad} of {len(points)} vertices have non-finite coordinates")
    return points


def _ply_element_counts(path: Path) -> dict[str, int]:
    """``{name: N}`` of the header lines ``element NAME N`` of a PLY file."""
    with open(path, "rb") as f:
        header = f.read(64 * 1024).split(b"end_header", 1)[0]
    counts = {}
    for line in header.splitlines():
        words = line.split()
        if len(words) == 3 and words[0] == b"element" and words[2].isdigit():
            counts[words[1].decode("ascii", "replace")] = int(words[2])
    return counts


# ---------------------------------------------------------------- test targets


def load_test_targets(
    root: str | os.PathLike, filename: str = "test_targets_bop19.json"
) -> dict[tuple[int, int], dict[int, int]]:
    """BOP19 targets as ``{(scene_id, im_id): {obj_id: inst_count}}``."""
    path = Path(root) / filename
    expected = "a list of {scene_id, im_id, obj_id, inst_count}"
    content = load_json(path, expected)
    if not isinstance(content, list):
        raise BOPFormatError(f"{path}: expected {expected}, got {type(content).__name__}")
    targets: dict[tuple[int, int], dict[int, int]] = {}
    for i, entry in enumerate(content):
        scene_id, im_id, obj_id = (
            _integer(entry, k, path, f"entry {i}") for k in ("scene_id", "im_id", "obj_id")
        )
        targets.setdefault((scene_id, im_id), {})[obj_id] = _integer(entry, "inst_count", path, f"entry {i}")
    return targets


# ---------------------------------------------------------------- scenes


@dataclass(frozen=True)
class GTInstance:
    """One annotated object instance of one image (``gt_id`` = its index in scene_gt.json's list)."""

    im_id: int
    gt_id: int
    obj_id: int
    R: np.ndarray  # (3, 3) float64 object-to-camera
    t: np.ndarray  # (3,) float64 mm
    visib_fract: float


@dataclass
class Scene:
    """The three annotation files of one scene, checked against each other."""

    scene_dir: Path
    scene_id: int
    cam_K: dict[int, np.ndarray]  # im_id -> (3, 3)
    instances: list[GTInstance] = field(default_factory=list)
    _images: dict[int, Path] | None = field(default=None, repr=False)

    def image_path(self, im_id: int) -> Path | None:
        """``rgb/`` (or ``gray/``) image of ``im_id`` with any of the BOP extensions, or None if absent."""
        if self._images is None:
            # one directory listing per scene instead of a stat per image and extension
            self._images = {}
            for sub in ("gray", "rgb"):  # rgb listed last so it wins when both exist
                folder = self.scene_dir / sub
                if folder.is_dir():
                    for p in folder.iterdir():
                        if _is_image_file(p):
                            self._images[int(p.stem)] = p
        return self._images.get(int(im_id))

    def mask_visib_path(self, im_id: int, gt_id: int) -> Path:
        return self.scene_dir / "mask_visib" / f"{im_id:06d}_{gt_id:06d}.png"


def list_scene_ids(split_dir: str | os.PathLike) -> list[int]:
    """Sorted integer names of the scene folders of a split."""
    split_dir = Path(split_dir)
    if not split_dir.is_dir():
        raise FileNotFoundError(
            f"{split_dir}: split folder not found; expected SPLIT/SCENE_ID/ scene folders"
        )
    return sorted(int(p.name) for p in split_dir.iterdir() if p.is_dir() and p.name.isdigit())


def _is_image_file(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_EXTENSIONS and path.stem.isdigit()


def split_image_paths(root: str | os.PathLike, splits: str | Sequence[str]) -> list[Path]:
    """Every image (``rgb/`` or ``gray/``, numeric name) of the scenes of ``splits``, sorted."""
    splits = (splits,) if isinstance(splits, str) else tuple(splits)
    paths = []
    for split in splits:
        for scene_id in list_scene_ids(Path(root) / split):
            for sub in ("rgb", "gray"):
                folder = Path(root) / split / f"{scene_id:06d}" / sub
                if folder.is_dir():
                    paths += [p for p in folder.iterdir() if _is_image_file(p)]
    return sorted(paths)


def load_scene(scene_dir: str | os.PathLike, obj_id: int | None = None) -> Scene:
    """Read and cross-check ``scene_gt.json``, ``scene_camera.json`` and ``scene_gt_info.json``.

    With ``obj_id`` only that object's instances are parsed into :class:`GTInstance` (the others are only
    checked for an ``obj_id``), which keeps large pbr scenes (thousands of annotations) fast to index.
    """
    scene_dir = Path(scene_dir)
    if not scene_dir.name.isdigit():
        raise ValueError(f"{scene_dir}: expected a scene folder named by its integer id (e.g. 000001)")
    scene_id = int(scene_dir.name)
    gt_path = scene_dir / "scene_gt.json"
    cam_path = scene_dir / "scene_camera.json"
    info_path = scene_dir / "scene_gt_info.json"
    gt_expected = "{im_id: [{obj_id, cam_R_m2c (9), cam_t_m2c (3)}, ...]}"
    cam_expected = "{im_id: {cam_K (9), depth_scale, ...}}"
    info_expected = "{im_id: [{visib_fract, px_count_all, bbox_obj, ...}, ...]}"
    scene_gt = _int_keyed(load_json(gt_path, gt_expected), gt_path, gt_expected)
    scene_cam = _int_keyed(load_json(cam_path, cam_expected), cam_path, cam_expected)
    scene_info = _int_keyed(load_json(info_path, info_expected), info_path, info_expected)

    _check_same_ids(scene_gt, gt_path, scene_cam, cam_path)
    _check_same_ids(scene_gt, gt_path, scene_info, info_path)

    cam_K = {
        im_id: _camera(entry, cam_path, f"scene {scene_id}, image {im_id}")
        for im_id, entry in scene_cam.items()
    }
    instances = []
    for im_id in sorted(scene_gt):
        gts, infos = scene_gt[im_id], scene_info[im_id]
        if not isinstance(gts, list) or not isinstance(infos, list) or len(gts) != len(infos):
            n_gt = len(gts) if isinstance(gts, list) else type(gts).__name__
            n_info = len(infos) if isinstance(infos, list) else type(infos).__name__
            raise BOPFormatError(
                f"{gt_path} and {info_path}: image {im_id} has {n_gt} annotations in the first and "
                f"{n_info} in "
                "the second; expected one scene_gt_info entry per scene_gt entry"
            )
        for gt_id, (gt, info) in enumerate(zip(gts, infos, strict=True)):
            where = f"scene {scene_id}, image {im_id}, instance {gt_id} (gt index)"
            gt_obj_id = _integer(gt, "obj_id", gt_path, where, minimum=1)
            if obj_id is None or gt_obj_id == obj_id:
                R, t = _pose(gt, gt_path, where)
                visib = _visible_fraction(info, info_path, where)
                instances.append(GTInstance(im_id, gt_id, gt_obj_id, R, t, visib))
    return Scene(scene_dir=scene_dir, scene_id=scene_id, cam_K=cam_K, instances=instances)


def _camera(entry, path: Path, where: str) -> np.ndarray:
    """The (3, 3) ``cam_K`` of one scene_camera.json entry, a valid pinhole matrix."""
    K = _numbers(entry, "cam_K", 9, path, where, "row-major 3x3 intrinsics").reshape(3, 3)
    problem = intrinsics_problem(K)
    if problem is not None:
        raise BOPFormatError(f"{path}: {where}: 'cam_K' = {K.reshape(-1).tolist()}: {problem}")
    return K


def _pose(gt, path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of one scene_gt.json entry: a rotation, and a translation in front of the camera."""
    R = _numbers(gt, "cam_R_m2c", 9, path, where, "row-major 3x3 rotation").reshape(3, 3)
    t = _numbers(gt, "cam_t_m2c", 3, path, where, "translation in mm")
    for name, value, problem in (
        ("cam_R_m2c", R, rotation_problem(R)),
        ("cam_t_m2c", t, translation_problem(t)),
    ):
        if problem is not None:
            raise BOPFormatError(f"{path}: {where}: '{name}' = {value.reshape(-1).tolist()}: {problem}")
    return R, t


def _visible_fraction(info, path: Path, where: str) -> float:
    visib = float(_numbers(info, "visib_fract", 1, path, where, "visible fraction in [0, 1]")[0])
    if not 0.0 <= visib <= 1.0:
        raise BOPFormatError(f"{path}: {where}: 'visib_fract' = {visib:g}; expected a value in [0, 1]")
    return visib


def _check_same_ids(a: dict, a_path: Path, b: dict, b_path: Path) -> None:
    only_a, only_b = sorted(set(a) - set(b)), sorted(set(b) - set(a))
    if only_a or only_b:
        raise BOPFormatError(
            f"{a_path} and {b_path} annotate different images: only in the first {only_a[:10]}"
            f"{'...' if len(only_a) > 10 else ''}, only in the second {only_b[:10]}"
            f"{'...' if len(only_b) > 10 else ''}; expected the same image ids"
        )
