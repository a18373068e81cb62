"""BOP objects: ids, names and symmetry lists of the datasets the paper reports (LM, LM-O, YCB-V), and the
facts of one object that training and evaluation read from a dataset (diameter, symmetry, box, points).

Ids are the BOP ones. ``SYMMETRIC_OBJ_IDS`` is bop_toolkit's list of objects evaluated with ADI (ADD-S)
instead of ADD; it is deliberately *not* derived from ``models_info.json``, whose ``symmetries_*`` fields
(used by MSSD/MSPD) also mark e.g. boxes with a 180-degree flip that the ADD(-S) protocol treats as
non-symmetric.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

LM_NAMES: dict[int, str] = {
    1: "ape",
    2: "benchvise",
    3: "bowl",
    4: "camera",
    5: "can",
    6: "cat",
    7: "cup",
    8: "driller",
    9: "duck",
    10: "eggbox",
    11: "glue",
    12: "holepuncher",
    13: "iron",
    14: "lamp",
    15: "phone",
}

YCBV_NAMES: dict[int, str] = {
    1: "002_master_chef_can",
    2: "003_cracker_box",
    3: "004_sugar_box",
    4: "005_tomato_soup_can",
    5: "006_mustard_bottle",
    6: "007_tuna_fish_can",
    7: "008_pudding_box",
    8: "009_gelatin_box",
    9: "010_potted_meat_can",
    10: "011_banana",
    11: "019_pitcher_base",
    12: "021_bleach_cleanser",
    13: "024_bowl",
    14: "025_mug",
    15: "035_power_drill",
    16: "036_wood_block",
    17: "037_scissors",
    18: "040_large_marker",
    19: "051_large_clamp",
    20: "052_extra_large_clamp",
    21: "061_foam_brick",
}

OBJECT_NAMES: dict[str, dict[int, str]] = {
    "lm": LM_NAMES,
    "lmo": {i: LM_NAMES[i] for i in (1, 5, 6, 8, 9, 10, 11, 12)},
    "ycbv": YCBV_NAMES,
}

# The objects each paper table reports, in the table's column/row order (LM drops bowl and cup).
PAPER_OBJECT_IDS: dict[str, tuple[int, ...]] = {
    "lm": (1, 2, 4, 5, 6, 8, 9, 10, 11, 12, 13, 14, 15),
    "lmo": (1, 5, 6, 8, 9, 10, 11, 12),
    "ycbv": tuple(range(1, 22)),
}

# bop_toolkit dataset_params.py: objects with ambiguous views, evaluated with ADI.
SYMMETRIC_OBJ_IDS: dict[str, frozenset[int]] = {
    "lm": frozenset({3, 7, 10, 11}),
    "lmo": frozenset({10, 11}),
    "ycbv": frozenset({1, 13, 14, 16, 18, 19, 20, 21}),
}

_BOX_KEYS = ("min_x", "min_y", "min_z", "size_x", "size_y", "size_z")


def object_name(dataset: str | None, obj_id: int) -> str:
    """Human-readable name of ``obj_id`` in ``dataset``; ``obj_XXXXXX`` for unknown datasets or ids."""
    names = OBJECT_NAMES.get((dataset or "").lower(), {})
    return names.get(int(obj_id), f"obj_{int(obj_id):06d}")


def symmetric_ids_from_models_info(models_info: Mapping[int, Mapping]) -> frozenset[int]:
    """Ids whose ``models_info`` entry declares any discrete or continuous symmetry."""
    return frozenset(
        int(obj_id)
        for obj_id, info in models_info.items()
        if info.get("symmetries_discrete") or info.get("symmetries_continuous")
    )


def symmetric_obj_ids(
    dataset: str | None = None, models_info: Mapping[int, Mapping] | None = None
) -> frozenset[int]:
    """Symmetric object ids for ADD(-S): bop_toolkit's list for a known dataset, else from ``models_info``.

    Raises ValueError when the dataset is unknown and no ``models_info`` is given.
    """
    key = (dataset or "").lower()
    if key in SYMMETRIC_OBJ_IDS:
        return SYMMETRIC_OBJ_IDS[key]
    if models_info is not None:
        return symmetric_ids_from_models_info(models_info)
    raise ValueError(
        f"dataset={dataset!r}: no symmetric-object list is known for it "
        f"(known: {sorted(SYMMETRIC_OBJ_IDS)}); "
        "pass models_info (from load_models_info) so symmetries can be read from it"
    )


def object_model_info(root: str | os.PathLike, obj_id: int, dataset: str | None = None) -> dict:
    """What training and evaluation need of BOP object ``obj_id``: diameter (mm), ADD(-S) symmetry, the
    models_info bounding box (``min_x``.., ``size_x``..; from the model points where models_info lacks it)
    and the model points (P, 3) in mm."""
    from cov2pose.data.bop_io import load_model_points, load_models_info

    infos = load_models_info(root)
    if obj_id not in infos:
        raise ValueError(f"{root}: models_info.json has no object {obj_id} (objects: {sorted(infos)})")
    info = infos[obj_id]
    points = np.asarray(load_model_points(root, obj_id), dtype=np.float64)
    box = {k: float(info[k]) for k in _BOX_KEYS if k in info}
    if len(box) < len(_BOX_KEYS):
        lo, hi = points.min(0), points.max(0)
        box = {
            **{f"min_{a}": float(v) for a, v in zip("xyz", lo, strict=True)},
            **{f"size_{a}": float(v) for a, v in zip("xyz", hi - lo, strict=True)},
        }
    return {
        "diameter": float(info["diameter"]),
        "symmetric": obj_id in symmetric_obj_ids(dataset, infos),
        "symmetries": symmetry_rotations(info),
        "box": box,
        "points": points,
    }


def symmetry_rotations(info: Mapping) -> dict:
    """The rotation parts of a ``models_info`` entry's symmetries, as JSON types: ``{"discrete": [3 x 3
    lists], "axis": [x, y, z] or None}`` (the first continuous axis; BOP lists at most one per object in
    LM, LM-O and YCB-V). Their translations are left out: the symmetry-aware rotation loss needs none."""
    discrete = [
        np.asarray(matrix, dtype=np.float64).reshape(4, 4)[:3, :3].tolist()
        for matrix in info.get("symmetries_discrete", [])
    ]
    continuous = info.get("symmetries_continuous", [])
    axis = None
    if continuous:
        axis = np.asarray(continuous[0]["axis"], dtype=np.float64)
        axis = (axis / np.linalg.norm(axis)).tolist()
    return {"discrete": discrete, "axis": axis}


def check_same_object(
    root: str | os.PathLike, obj_id: int, diameter: float | None, where: str | os.PathLike
) -> None:
    """Raise ValueError (naming ``where``) unless ``root`` has object ``obj_id`` with this ``diameter`` (1%):
    a model trained on one object must not be scored on another that shares its id."""
    from cov2pose.data.bop_io import load_models_info

    infos = load_models_info(root)
    if obj_id not in infos:
        raise ValueError(
            f"{where}: checkpoint made for object {obj_id}, which {root} does not have "
            f"(objects: {sorted(infos)})"
        )
    found = float(infos[obj_id]["diameter"])
    if diameter and abs(found - float(diameter)) > 0.01 * float(diameter):
        raise ValueError(
            f"{where}: checkpoint made for object {obj_id} of diameter {float(diameter):.1f} mm, but object "
            f"{obj_id} of {root} has diameter {found:.1f} mm: a different object under the same id"
        )
