"""BOP datasets (LM, LM-O, YCB-V, cov2pose's synthetic ones): the per-object Dataset and the file readers.

This module gathers the public BOP API; the code lives in :mod:`~cov2pose.data.bop_io` (files, no torch),
:mod:`~cov2pose.data.bop_dataset` (the torch Dataset), :mod:`~cov2pose.data.results` (BOP19 results CSV),
:mod:`~cov2pose.data.splits` (the paper's splits) and :mod:`~cov2pose.data.bop_objects` (names, symmetries,
one object's diameter, box and points).
"""

from __future__ import annotations

from cov2pose.data.bop_dataset import (
    BOPObjectDataset,
    default_min_visib_fract,
    train_val_indices,
    train_val_split,
)
from cov2pose.data.bop_io import (
    BOPFormatError,
    find_models_dir,
    list_scene_ids,
    load_model_points,
    load_models_info,
    load_scene,
    load_test_targets,
    split_image_paths,
)
from cov2pose.data.bop_objects import (
    OBJECT_NAMES,
    PAPER_OBJECT_IDS,
    SYMMETRIC_OBJ_IDS,
    check_same_object,
    object_model_info,
    object_name,
    symmetric_obj_ids,
)
from cov2pose.data.results import read_results_csv, results_filename, write_results_csv
from cov2pose.data.splits import PaperSplits, paper_splits

__all__ = [
    "BOPFormatError",
    "BOPObjectDataset",
    "OBJECT_NAMES",
    "PAPER_OBJECT_IDS",
    "PaperSplits",
    "SYMMETRIC_OBJ_IDS",
    "check_same_object",
    "default_min_visib_fract",
    "find_models_dir",
    "list_scene_ids",
    "load_model_points",
    "load_models_info",
    "load_scene",
    "load_test_targets",
    "object_model_info",
    "object_name",
    "paper_splits",
    "read_results_csv",
    "results_filename",
    "split_image_paths",
    "symmetric_obj_ids",
    "train_val_indices",
    "train_val_split",
    "write_results_csv",
]
