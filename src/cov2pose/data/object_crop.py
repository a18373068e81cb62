"""Object-centred crops as a virtual camera: a BOP dataset re-imaged around each target's 2D box.

Cropping around the object and zooming in (as GDR-Net and CDPN do) gives the network more pixels of the
object. A plain crop breaks the pinhole model a whole-image network relies on: the same crop arises from
different translations (wherever the box was) and from different egocentric rotations (the viewing ray
differs). A *virtual camera* does not: the camera is turned about its centre until its optical axis passes
through the box centre (the rotation ``R_v``) and given one focal length ``f`` for every crop and a square
image of ``size`` pixels; the source image maps onto the virtual one by the homography
``H = K_v R_v K^-1``. The virtual image is an exact pinhole image of the same scene; the pose in the virtual
camera is ``(R_v R, R_v t)`` (the allocentric rotation of GDR-Net, for free), its translation close to
``(0, 0, |t|)`` and readable from the centred appearance because ``f`` is the same for every crop. So the
unchanged network, loss and training code learn on the cropped dataset (``cov2pose crop``).

Errors that do not depend on the camera frame are the same in both cameras (ADD, ADD-S, the rotation
geodesic, the translation error's norm: the common rotation ``R_v`` cancels); the depth error is measured
along the viewing ray, and pixel scores (VSD, MSPD) are in the virtual image's pixels.
:func:`uncrop_results` maps a results CSV back to the source images and cameras.

The box is each instance's ``bbox_visib`` from ``scene_gt_info.json``: a ground-truth box, the setting of
a perfect 2D detector, which every result on a cropped dataset has to state; or, for the test splits, a
detector's box from a BOP detections file (:mod:`cov2pose.data.detections`), a target without a detection
then being a miss. The training splits' box centres can be jittered (``CropSpec.jitter``) so that the
network also sees objects off the crop's centre, as a detector's boxes will put them (GDR-Net's dynamic
zoom-in shifts its training boxes the same way; their scale needs no jitter, the focal length being fixed).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cov2pose.data.bop_io import list_scene_ids, load_json, load_scene
from cov2pose.data.detections import Detection, assign_detections, read_detections
from cov2pose.data.synthetic.bop_writer import bbox_of, dump_json, write_jpg, write_png

CROP_INFO = "crop_info.json"  # at the cropped dataset's root
SCENE_CROPS = "crop_scene_info.json"  # in each scene: the source image, annotation and R_v of each crop


def rotation_to_ray(K: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The smallest rotation ``R_v`` that turns the viewing ray of pixel ``uv`` onto the optical axis.

    K (3, 3) intrinsics, uv (2,) pixel -> (3, 3) rotation with ``R_v @ d = (0, 0, 1)`` for the unit ray
    ``d`` through ``uv`` (Rodrigues about ``d x z``; the identity for the principal point).
    """
    d = np.linalg.solve(np.asarray(K, np.float64), np.array([uv[0], uv[1], 1.0]))
    d /= np.linalg.norm(d)
    axis = np.cross(d, [0.0, 0.0, 1.0])
    sin, cos = np.linalg.norm(axis), d[2]
    if sin < 1e-12:
        return np.eye(3)
    k = axis / sin
    k_hat = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + sin * k_hat + (1.0 - cos) * k_hat @ k_hat


def virtual_intrinsics(focal: float, size: int) -> np.ndarray:
    """K of a square ``size`` x ``size`` image with focal length ``focal`` (px) and the principal point at
    its centre ((size - 1) / 2: BOP and OpenCV put pixel centres at integer coordinates)."""
    c = (size - 1) / 2.0
    return np.array([[focal, 0.0, c], [0.0, focal, c], [0.0, 0.0, 1.0]])


def source_to_virtual_homography(K: np.ndarray, K_virtual: np.ndarray, R_v: np.ndarray) -> np.ndarray:
    """(3, 3) H mapping homogeneous source pixels to virtual pixels: ``K_virtual R_v K^-1``."""
    return K_virtual @ R_v @ np.linalg.inv(K)


def pose_to_virtual(R: np.ndarray, t: np.ndarray, R_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object-to-camera pose (R (3, 3), t (3,)) in the virtual camera turned by ``R_v``."""
    return R_v @ R, R_v @ t


def pose_from_virtual(R: np.ndarray, t: np.ndarray, R_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`pose_to_virtual`: a virtual-camera pose back in the source camera."""
    return R_v.T @ R, R_v.T @ t


def warp_to_virtual(image: np.ndarray, H: np.ndarray, size: int, nearest: bool = False) -> np.ndarray:
    """The virtual ``size`` x ``size`` image of ``image`` (H0, W0[, 3]); outside the source: zeros.
    ``nearest`` for masks and depth (no blending across object borders)."""
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.warpPerspective(image, H, (size, size), flags=flags, borderMode=cv2.BORDER_CONSTANT)


def warp_depth(depth: np.ndarray, K: np.ndarray, K_virtual: np.ndarray, R_v: np.ndarray, size: int):
    """Virtual depth (size, size) float64 mm of a source depth map (H0, W0) in mm (0: no depth).

    A point seen at source pixel p with depth z is ``X = z K^-1 p``; its virtual depth is ``(R_v X)_z``.
    """
    H = source_to_virtual_homography(K, K_virtual, R_v)
    z = warp_to_virtual(depth.astype(np.float32), H, size, nearest=True).astype(np.float64)
    v, u = np.mgrid[0:size, 0:size].astype(np.float64)
    rays = np.linalg.inv(K_virtual) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    # the point lambda r on virtual ray r (r_z = 1): virtual depth lambda, source depth lambda (R_v^T r)_z
    source_depth_per_unit = (R_v.T @ rays)[2].reshape(size, size)
    return z / source_depth_per_unit


@dataclass(frozen=True)
class CropSpec:
    """How to crop: a ``size`` x ``size`` virtual image per instance, one ``focal`` length (px) for all.

    ``focal`` None: chosen from the first split's boxes so that the median box spans 1 / ``box_scale`` of
    the image (:func:`focal_for_boxes`); every split is then cropped with that one focal length.
    ``jitter``: the training splits' (``train*``) box centres move by up to ``jitter`` times the box's width
    and height, uniformly and independently per instance (reproducible from ``seed``).
    """

    size: int = 256
    focal: float | None = None
    box_scale: float = 1.5
    min_visib_fract: float = 0.0
    jitter: float = 0.0
    seed: int = 0

    def __post_init__(self):
        if self.size < 8:
            raise ValueError(f"size={self.size}: expected a crop of at least 8 pixels")
        if self.focal is not None and not self.focal > 0:
            raise ValueError(f"focal={self.focal}: expected a positive focal length in pixels")
        if not self.box_scale >= 1.0:
            raise ValueError(f"box_scale={self.box_scale}: expected >= 1 (the crop holds the whole box)")
        if not 0.0 <= self.jitter <= 0.5:
            raise ValueError(f"jitter={self.jitter}: expected a fraction of the box in [0, 0.5]")


@dataclass(frozen=True)
class _Crop:
    """One instance to crop: where it is in the source, its box centre and camera."""

    scene_id: int
    im_id: int
    gt_id: int
    obj_id: int
    R: np.ndarray
    t: np.ndarray
    visib_fract: float
    K: np.ndarray
    image: Path  # the source image (rgb/ or gray/)
    box: tuple[float, float, float, float]  # centred on: x, y, w, h (BOP: w = x_max - x_min)

    @property
    def centre(self) -> np.ndarray:
        x, y, w, h = self.box
        return np.array([x + w / 2.0, y + h / 2.0])


def _scene_crops(scene_dir: Path, obj_ids: Sequence[int], min_visib_fract: float) -> list[_Crop]:
    """The instances of ``obj_ids`` with a visible box, in image then annotation order."""
    scene = load_scene(scene_dir)
    info_path = scene_dir / "scene_gt_info.json"
    info = {int(k): v for k, v in load_json(info_path, "{im_id: [{bbox_visib, ...}]}").items()}
    crops = []
    for inst in scene.instances:
        if inst.obj_id not in obj_ids or inst.visib_fract < min_visib_fract:
            continue
        box = info[inst.im_id][inst.gt_id].get("bbox_visib")
        if not (isinstance(box, list) and len(box) == 4):
            raise ValueError(
                f"{info_path}: image {inst.im_id}, instance {inst.gt_id}: no bbox_visib [x, y, w, h]"
            )
        if box[2] <= 0 or box[3] <= 0:
            continue  # not visible: no box to crop around
        crops.append(
            _Crop(
                scene.scene_id,
                inst.im_id,
                inst.gt_id,
                inst.obj_id,
                inst.R,
                inst.t,
                inst.visib_fract,
                scene.cam_K[inst.im_id],
                _image_of(scene, inst.im_id),
                (float(box[0]), float(box[1]), float(box[2]), float(box[3])),
            )
        )
    return crops


def _image_of(scene, im_id: int) -> Path:
    path = scene.image_path(im_id)
    if path is None:
        raise FileNotFoundError(f"{scene.scene_dir}: no rgb/ or gray/ image {im_id:06d}")
    return path


def focal_for_boxes(crops: Sequence[_Crop], size: int, box_scale: float) -> float:
    """The focal length (px) at which the median box, seen by the virtual camera, spans
    ``size / box_scale`` pixels: ``size * median(f_source / box side) / box_scale``."""
    if not crops:
        raise ValueError("no instance with a visible box to choose the crop's focal length from")
    ratios = [0.5 * (c.K[0, 0] + c.K[1, 1]) / max(c.box[2] + 1.0, c.box[3] + 1.0) for c in crops]
    return float(size * np.median(ratios) / box_scale)


def crop_dataset(
    source: str | os.PathLike,
    out: str | os.PathLike,
    splits: Sequence[str],
    obj_ids: Sequence[int],
    spec: CropSpec = CropSpec(),
    progress: bool = True,
    detections: str | os.PathLike | None = None,
) -> Path:
    """Write the virtual-camera crops of ``obj_ids`` in ``splits`` of the BOP dataset ``source`` as a BOP
    dataset at ``out`` (a new folder): one image per instance, the same scene ids, the models copied.

    ``detections``: a BOP detections JSON whose boxes the test splits (``test*``) are cropped around
    instead of the ground truth's; a target instance without a detection gets no image (a miss).
    Returns ``out``; ``out/crop_info.json`` records the spec, the focal length used, the source, where each
    split's boxes came from (and the detections file's SHA-256), the targets missed, and each scene's
    ``crop_scene_info.json`` the source image, annotation, box and ``R_v`` of every cropped image.
    """
    import tempfile

    source, out = Path(source), Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"{out}: exists and is not an empty folder; cov2pose crop writes a new dataset")
    detected = None if detections is None else read_detections(detections)
    planned = {split: _split_crops(source, split, obj_ids, spec, detected) for split in splits}
    plans = {split: scenes for split, (scenes, _) in planned.items()}
    first = [c for crops in plans[splits[0]].values() for c in crops]
    if not first:
        raise ValueError(
            f"{source / splits[0]}: no instance of objects {list(obj_ids)} with a visible box "
            f"(visib_fract >= {spec.min_visib_fract}); check --objects and --splits"
        )
    focal = spec.focal or focal_for_boxes(first, spec.size, spec.box_scale)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        for name in ("models", "models_eval"):
            if (source / name).is_dir():
                shutil.copytree(source / name, staging / name)
        _write_splits(source, staging, plans, focal, spec.size, progress)
        info = {
            **crop_settings(source, splits, obj_ids, spec, detections),
            "focal": focal,
            "targets_without_detection": {split: missed for split, (_, missed) in planned.items() if missed},
        }
        (staging / CROP_INFO).write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
        if out.exists():
            out.rmdir()  # empty, checked above
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)  # only this call's own staging folder
        raise
    return out


def _write_splits(source: Path, staging: Path, plans: dict, focal: float, size: int, progress: bool) -> None:
    """Every planned scene, and the test splits' BOP19 targets (one instance per cropped image)."""
    from tqdm.auto import tqdm

    targets = []
    total = sum(len(crops) for scenes in plans.values() for crops in scenes.values())
    with tqdm(total=total, desc="crop", unit="image", disable=not progress) as bar:
        for split, scenes in plans.items():
            for scene_id, crops in scenes.items():
                scene = Path(split) / f"{scene_id:06d}"
                has_depth = (source / scene / "depth").is_dir()
                _write_scene(source / scene, staging / scene, crops, focal, size, has_depth)
                bar.update(len(crops))
                if split.startswith("test"):
                    targets += [
                        {"scene_id": scene_id, "im_id": i, "obj_id": c.obj_id, "inst_count": 1}
                        for i, c in enumerate(crops)
                    ]
    if targets:
        dump_json(staging / "test_targets_bop19.json", targets, one_line_entries=False)


def crop_settings(
    source: str | os.PathLike,
    splits: Sequence[str],
    obj_ids: Sequence[int],
    spec: CropSpec,
    detections: str | os.PathLike | None,
) -> dict:
    """What a :func:`crop_dataset` output is made from, as its crop_info.json records it: the source, splits,
    objects, ``spec`` (the jitter and its seed in the training splits' box sources), and the detections
    file's path and SHA-256."""
    digest = None if detections is None else hashlib.sha256(Path(detections).read_bytes()).hexdigest()
    return {
        "source": str(Path(source).resolve()),
        "splits": list(splits),
        "objects": [int(o) for o in obj_ids],
        "size": spec.size,
        "focal_requested": spec.focal,
        "box_scale": spec.box_scale,
        "min_visib_fract": spec.min_visib_fract,
        "box": {split: box_source(split, spec, detections) for split in splits},
        "detections_sha256": digest,
    }


def crops_made_with(
    out: str | os.PathLike,
    source: str | os.PathLike,
    splits: Sequence[str],
    obj_ids: Sequence[int],
    spec: CropSpec,
    detections: str | os.PathLike | None,
) -> bool:
    """Whether ``out`` is a whole :func:`crop_dataset` output (written in one rename) of these arguments: its
    crop_info.json records the same :func:`crop_settings`, so cropping again would write the same images."""
    try:
        info = json.loads((Path(out) / CROP_INFO).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    wanted = crop_settings(source, splits, obj_ids, spec, detections)
    return isinstance(info, dict) and {key: info.get(key) for key in wanted} == wanted


def box_source(split: str, spec: CropSpec, detections: str | os.PathLike | None) -> str:
    """Where the boxes of ``split``'s crops come from, in words (crop_info.json, the evaluation report)."""
    if detections is not None and split.startswith("test"):
        return f"detections of {Path(detections).resolve()} (the best inst_count per target, by score)"
    truth = "bbox_visib of scene_gt_info.json (ground truth: a perfect detector)"
    if spec.jitter and split.startswith("train"):
        return f"{truth}, centre jittered by up to {spec.jitter} of its width and height (seed {spec.seed})"
    return truth


def _split_crops(
    source: Path, split: str, obj_ids, spec: CropSpec, detections: Mapping | None
) -> tuple[dict[int, list[_Crop]], list[dict]]:
    """The crops of each scene of ``split`` with their boxes, and the targets no detection covers."""
    scenes, missed = {}, []
    for sid in list_scene_ids(source / split):
        crops = _scene_crops(source / split / f"{sid:06d}", obj_ids, spec.min_visib_fract)
        if detections is not None and split.startswith("test"):
            crops, lost = _detected_crops(crops, detections)
            missed += lost
        elif spec.jitter and split.startswith("train"):
            crops = [_jittered(crop, spec.jitter, spec.seed) for crop in crops]
        if crops:
            scenes[sid] = crops
    return scenes, missed


def _detected_crops(crops: Sequence[_Crop], detections: Mapping) -> tuple[list[_Crop], list[dict]]:
    """``crops`` (one scene's target instances) centred on their detections, and the instances missed."""
    groups: dict[tuple[int, int], list[_Crop]] = {}
    for crop in crops:
        groups.setdefault((crop.im_id, crop.obj_id), []).append(crop)
    kept, missed = [], []
    for (im_id, obj_id), group in groups.items():
        found: list[Detection] = detections.get((group[0].scene_id, im_id, obj_id), [])
        for crop, detection in zip(group, assign_detections([c.box for c in group], found), strict=True):
            if detection is None:
                missed.append(
                    {"scene_id": crop.scene_id, "im_id": im_id, "obj_id": obj_id, "gt_id": crop.gt_id}
                )
            else:
                kept.append(dataclasses.replace(crop, box=detection.box))
    return sorted(kept, key=lambda c: (c.im_id, c.gt_id)), missed


def _jittered(crop: _Crop, jitter: float, seed: int) -> _Crop:
    """``crop`` with its box centre moved by up to ``jitter`` of the box (the same move for the same seed)."""
    rng = np.random.default_rng([seed, crop.scene_id, crop.im_id, crop.gt_id])
    x, y, w, h = crop.box
    dx, dy = rng.uniform(-jitter, jitter, size=2) * (w, h)
    return dataclasses.replace(crop, box=(x + dx, y + dy, w, h))


def _write_scene(
    src_dir: Path, dst_dir: Path, crops: Sequence[_Crop], focal: float, size: int, has_depth: bool
) -> None:
    """One cropped scene: image i is crop i (rgb, mask, mask_visib, depth), with its BOP annotations."""
    for sub in ("rgb", "mask", "mask_visib") + (("depth",) if has_depth else ()):
        (dst_dir / sub).mkdir(parents=True)
    K_v = virtual_intrinsics(focal, size)
    cameras = {int(k): v for k, v in load_json(src_dir / "scene_camera.json", "{im_id: {cam_K}}").items()}
    files: dict[str, dict] = {"scene_camera": {}, "scene_gt": {}, "scene_gt_info": {}, "crop_scene_info": {}}
    for i, crop in enumerate(crops):
        depth_scale = float(cameras[crop.im_id].get("depth_scale", 1.0))
        R_v = rotation_to_ray(crop.K, crop.centre)
        masks = _write_images(
            src_dir, dst_dir, f"{i:06d}", crop, K_v, R_v, size, depth_scale if has_depth else None
        )
        R, t = pose_to_virtual(crop.R, crop.t, R_v)
        files["scene_camera"][str(i)] = {"cam_K": K_v.reshape(9).tolist(), "depth_scale": depth_scale}
        files["scene_gt"][str(i)] = [
            {"cam_R_m2c": R.reshape(9).tolist(), "cam_t_m2c": t.tolist(), "obj_id": crop.obj_id}
        ]
        full, visib = masks
        files["scene_gt_info"][str(i)] = [
            {
                "bbox_obj": bbox_of(full),
                "bbox_visib": bbox_of(visib),
                "px_count_all": int(full.sum()),
                "px_count_visib": int(visib.sum()),
                "visib_fract": crop.visib_fract,  # the source's: occlusion, not the crop's border
            }
        ]
        files["crop_scene_info"][str(i)] = {
            "im_id": crop.im_id,
            "gt_id": crop.gt_id,
            "R_v": R_v.reshape(9).tolist(),
            "box": list(crop.box),  # the box the crop is centred on (x, y, w, h in the source image)
        }
    for name, content in files.items():
        dump_json(dst_dir / f"{name}.json", content)


def _write_images(src_dir, dst_dir, name, crop: _Crop, K_v, R_v, size: int, depth_scale: float | None):
    """Warp the crop's rgb, masks (and depth, unless ``depth_scale`` is None) into ``dst_dir``; returns the
    warped (full, visible) masks."""
    from cov2pose.data.base import read_mask, read_rgb

    H = source_to_virtual_homography(crop.K, K_v, R_v)
    rgb_path = crop.image
    rgb = warp_to_virtual(read_rgb(rgb_path), H, size)
    suffix = rgb_path.suffix.lower()
    (write_jpg if suffix in (".jpg", ".jpeg") else write_png)(dst_dir / "rgb" / f"{name}{suffix}", rgb)
    masks = []
    for sub in ("mask", "mask_visib"):
        mask = warp_to_virtual(
            read_mask(src_dir / sub / f"{crop.im_id:06d}_{crop.gt_id:06d}.png"), H, size, True
        )
        write_png(dst_dir / sub / f"{name}_000000.png", mask * np.uint8(255))
        masks.append(mask)
    if depth_scale is not None:
        depth_path = src_dir / "depth" / f"{crop.im_id:06d}.png"
        depth = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
        if depth is None:
            raise ValueError(f"{depth_path}: cannot read the depth image (expected a uint16 png)")
        depth_v = warp_depth(depth.astype(np.float64) * depth_scale, crop.K, K_v, R_v, size)
        write_png(dst_dir / "depth" / f"{name}.png", np.round(depth_v / depth_scale).astype(np.uint16))
    return masks


def uncrop_results(
    results_csv: str | os.PathLike,
    crop_root: str | os.PathLike,
    out_csv: str | os.PathLike,
    split: str = "test",
) -> Path:
    """A BOP19 results CSV of the cropped ``split``, mapped back to the source images and cameras: each
    row's (scene_id, im_id) becomes its source image and its pose :func:`pose_from_virtual`'s."""
    from cov2pose.data.results import read_results_csv, write_results_csv

    split_dir = Path(crop_root) / split
    provenance = {
        scene_id: load_json(split_dir / f"{scene_id:06d}" / SCENE_CROPS, "{im_id: {im_id, gt_id, R_v}}")
        for scene_id in list_scene_ids(split_dir)
    }
    out_rows = []
    for row in read_results_csv(results_csv):
        entry = provenance.get(row["scene_id"], {}).get(str(row["im_id"]))
        if entry is None:
            raise ValueError(
                f"{results_csv}: scene {row['scene_id']} image {row['im_id']} is not a cropped image of "
                f"{split_dir}"
            )
        R_v = np.asarray(entry["R_v"], np.float64).reshape(3, 3)
        R, t = pose_from_virtual(row["R"], row["t"], R_v)
        out_rows.append({**row, "im_id": int(entry["im_id"]), "R": R, "t": t})
    return write_results_csv(out_csv, out_rows)


def crop_provenance(root: str | os.PathLike, split: str) -> tuple[str | None, dict[int, int]]:
    """Where the crops of ``split`` of the dataset at ``root`` were centred (None: not a cropped dataset) and
    how many target instances of each object no detection covered (they have no image there)."""
    path = Path(root) / CROP_INFO
    if not path.is_file():
        return None, {}
    info = load_json(path, "the crop_info.json that cov2pose crop writes")
    boxes = info.get("box")
    source = boxes.get(split) if isinstance(boxes, dict) else boxes  # a string before detections existed
    missed = Counter(int(t["obj_id"]) for t in info.get("targets_without_detection", {}).get(split, []))
    return source, dict(missed)
