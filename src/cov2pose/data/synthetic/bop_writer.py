"""Writing the BOP dataset layout: models, camera, scenes (written under a temporary name, then renamed).

Layout (https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md)::

    camera.json  test_targets_bop19.json  models/{models_info.json, obj_000001.ply, obj_000001.png}
    {train_pbr,test}/000000/{scene_camera,scene_gt,scene_gt_info}.json  rgb/ depth/ mask/ mask_visib/
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from cov2pose._files import write_text_atomic
from cov2pose.data.synthetic.objects import ObjectModel, models_info_entry


def dump_json(path: Path, data, one_line_entries: bool = True) -> None:
    """Write JSON with one top-level entry per line (readable, diff-friendly, deterministic)."""
    path = Path(path)
    if one_line_entries and isinstance(data, dict):
        body = ",\n".join(f"  {json.dumps(str(k))}: {json.dumps(v)}" for k, v in data.items())
        text = "{\n" + body + "\n}\n"
    elif one_line_entries and isinstance(data, list):
        text = "[\n" + ",\n".join(f"  {json.dumps(v)}" for v in data) + "\n]\n"
    else:
        text = json.dumps(data, indent=2) + "\n"
    write_text_atomic(path, text)


def write_ply(path: Path, model: ObjectModel, texture_name: str | None = None) -> None:
    """Binary little-endian PLY as bop_toolkit's ``inout.load_ply`` reads it.

    Vertex properties: x y z nx ny nz (float), then red green blue (uchar) for vertex-coloured meshes or
    texture_u texture_v (float) with a ``comment TextureFile`` line for textured ones.
    """
    mesh = model.mesh
    n = len(mesh.vertices)
    textured = texture_name is not None
    header = ["ply", "format binary_little_endian 1.0", "comment cov2pose synthetic model, units: mm"]
    if textured:
        header.append(f"comment TextureFile {texture_name}")
    header += [f"element vertex {n}"] + [f"property float {p}" for p in ("x", "y", "z", "nx", "ny", "nz")]
    fields = [("pos", "<f4", 3), ("normal", "<f4", 3)]
    if textured:
        header += ["property float texture_u", "property float texture_v"]
        fields.append(("uv", "<f4", 2))
    else:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
        fields.append(("rgb", "u1", 3))
    header += [f"element face {len(mesh.faces)}", "property list uchar int vertex_indices", "end_header"]
    vertices = np.zeros(n, dtype=[(name, dtype, (size,)) for name, dtype, size in fields])
    vertices["pos"] = mesh.vertices
    vertices["normal"] = mesh.normals
    if textured:
        vertices["uv"] = mesh.uv
    else:
        colors = mesh.colors if mesh.colors is not None else np.full((n, 3), 0.7)
        vertices["rgb"] = np.clip(np.round(np.asarray(colors) * 255), 0, 255)
    faces = np.zeros(len(mesh.faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    faces["n"] = 3
    faces["idx"] = mesh.faces
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(vertices.tobytes())
        f.write(faces.tobytes())


def write_models(out_dir: Path, objects: list[ObjectModel]) -> dict:
    """Write models/ (PLY per object, textures, models_info.json) via a temporary folder; return the info."""
    final = Path(out_dir) / "models"
    tmp = Path(out_dir) / ".models.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    info = {}
    for obj_id, model in enumerate(objects, start=1):
        stem = f"obj_{obj_id:06d}"
        texture_name = None
        if model.mesh.texture is not None and model.mesh.uv is not None:
            texture_name = f"{stem}.png"
            write_png(tmp / texture_name, model.mesh.texture)
        write_ply(tmp / f"{stem}.ply", model, texture_name)
        info[str(obj_id)] = models_info_entry(model)
    dump_json(tmp / "models_info.json", info)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    return info


# PNG encoder settings per kind of image, chosen for speed (measured with cv2 4.14 at 640x480: noisy
# RGB 9 ms, depth 4 ms, mask 0.6 ms, against 45 / 7 / 3.5 ms for cv2's defaults). Any PNG reader decodes them.
_PNG_RGB = [
    cv2.IMWRITE_PNG_COMPRESSION,
    1,
    cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_SUB,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
]
_PNG_DEPTH = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]
_PNG_MASK = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]


def write_png(path: Path, image: np.ndarray, params: list[int] | None = None) -> None:
    """PNG of an RGB (H, W, 3) uint8 or a single-channel uint8/uint16 image; raises on failure."""
    data = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else np.ascontiguousarray(image)
    if params is None:
        params = _PNG_RGB if image.ndim == 3 else _PNG_DEPTH if image.dtype == np.uint16 else _PNG_MASK
    if not cv2.imwrite(str(path), data, params):
        raise OSError(f"could not write image {path}")


def write_jpg(path: Path, image: np.ndarray, quality: int = 95) -> None:
    if not cv2.imwrite(
        str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    ):
        raise OSError(f"could not write image {path}")


def bbox_of(mask: np.ndarray) -> list[int]:
    """[x, y, width, height] of a mask's non-zero pixels, as bop_toolkit's calc_2d_bbox computes it
    (width = x_max - x_min); [-1, -1, -1, -1] for an empty mask. mask: (H, W) uint8 or bool."""
    mask = mask.view(np.uint8) if mask.dtype == bool else mask
    if not cv2.countNonZero(mask):
        return [-1, -1, -1, -1]
    x, y, w, h = cv2.boundingRect(mask)  # w, h count pixels: x_max - x_min + 1
    return [int(x), int(y), int(w - 1), int(h - 1)]


class SceneWriter:
    """Collects one BOP scene in ``.<scene>.partial`` and renames it to ``<scene>`` when finished."""

    def __init__(self, split_dir: Path, scene_id: int, rgb_format: str = "png", write_depth: bool = True):
        self.final = Path(split_dir) / f"{scene_id:06d}"
        self.tmp = Path(split_dir) / f".{scene_id:06d}.partial"
        shutil.rmtree(self.tmp, ignore_errors=True)
        subdirs = ["rgb", "mask", "mask_visib"] + (["depth"] if write_depth else [])
        for sub in subdirs:
            (self.tmp / sub).mkdir(parents=True)
        self.rgb_format, self.write_depth = rgb_format, write_depth
        self.camera: dict = {}
        self.gt: dict = {}
        self.gt_info: dict = {}

    def add_image(self, im_id, rgb, depth_mm, K, depth_scale, gts, masks_full, masks_visib) -> list[dict]:
        """Write one image and its masks; gts: list of (obj_id, R, t). Returns its gt_info entries."""
        name = f"{im_id:06d}"
        if self.rgb_format == "jpg":
            write_jpg(self.tmp / "rgb" / f"{name}.jpg", rgb)
        else:
            write_png(self.tmp / "rgb" / f"{name}.png", rgb)
        if self.write_depth:
            if depth_mm.min() < 0 or depth_mm.max() / depth_scale > 65535:
                raise ValueError(f"depth of image {im_id} does not fit uint16 with depth_scale {depth_scale}")
            depth = (depth_mm * np.float32(1.0 / depth_scale) + np.float32(0.5)).astype(np.uint16)
            write_png(self.tmp / "depth" / f"{name}.png", depth)
        valid = (depth_mm > 0).view(np.uint8)
        infos = []
        for gt_idx, (full, visib) in enumerate(zip(masks_full, masks_visib, strict=True)):
            full = np.asarray(full, dtype=bool).view(np.uint8)  # 0/1
            visib = np.asarray(visib, dtype=bool).view(np.uint8)
            write_png(self.tmp / "mask" / f"{name}_{gt_idx:06d}.png", full * np.uint8(255))
            write_png(self.tmp / "mask_visib" / f"{name}_{gt_idx:06d}.png", visib * np.uint8(255))
            px_all, px_visib = cv2.countNonZero(full), cv2.countNonZero(visib)
            infos.append(
                {
                    "bbox_obj": bbox_of(full),
                    "bbox_visib": bbox_of(visib),
                    "px_count_all": px_all,
                    "px_count_valid": cv2.countNonZero(cv2.bitwise_and(full, valid)),
                    "px_count_visib": px_visib,
                    "visib_fract": px_visib / px_all if px_all else 0.0,
                }
            )
        self.camera[str(im_id)] = {
            "cam_K": [float(x) for x in np.asarray(K).reshape(9)],
            "depth_scale": depth_scale,
        }
        self.gt[str(im_id)] = [
            {
                "cam_R_m2c": [float(x) for x in np.asarray(R).reshape(9)],
                "cam_t_m2c": [float(x) for x in np.asarray(t).reshape(3)],
                "obj_id": int(obj_id),
            }
            for obj_id, R, t in gts
        ]
        self.gt_info[str(im_id)] = infos
        return infos

    def finish(self) -> Path:
        dump_json(self.tmp / "scene_camera.json", self.camera)
        dump_json(self.tmp / "scene_gt.json", self.gt)
        dump_json(self.tmp / "scene_gt_info.json", self.gt_info)
        shutil.rmtree(self.final, ignore_errors=True)
        os.replace(self.tmp, self.final)
        return self.final
