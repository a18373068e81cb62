"""Which BOP splits the paper trains and tests on, per dataset."""

from __future__ import annotations

from typing import NamedTuple


class PaperSplits(NamedTuple):
    """Training split folders (concatenated), the test split folder, and how the paper uses them."""

    train: tuple[str, ...]
    test: str
    test_targets_only: bool
    note: str


_PAPER_SPLITS = {
    "lm": PaperSplits(
        ("train",),
        "test",
        False,
        "LM: BOP 'train' split for training, every annotated test image of the object for testing. The paper "
        "follows GDR-Net's protocol (85% of the real images for testing); that 15/85 list is not a BOP "
        "split: "
        "pass it to BOPObjectDataset(images=...) to reproduce it exactly.",
    ),
    "lmo": PaperSplits(
        ("train_pbr",),
        "test",
        False,
        "LM-O: trained on the physically-based renderings (train_pbr), tested on all 1214 annotated test "
        "images; targets_only=True restricts the test to the BOP19 targets.",
    ),
    "ycbv": PaperSplits(
        ("train_real", "train_pbr"),
        "test",
        False,
        "YCB-V: trained on the real training videos plus the pbr renderings, tested on the BOP test split; "
        "targets_only=True restricts it to the BOP19 targets.",
    ),
    "synthetic": PaperSplits(
        ("train_pbr",),
        "test",
        False,
        "cov2pose's synthetic BOP datasets (cov2pose synth): train_pbr for training, test for testing.",
    ),
}


def paper_splits(dataset_name: str) -> PaperSplits:
    """The paper's training and test splits for ``lm``, ``lmo``, ``ycbv`` (and cov2pose's ``synthetic``)."""
    key = dataset_name.lower().replace("-", "").replace("_", "")
    key = {"linemod": "lm", "lmocc": "lmo", "linemodocclusion": "lmo", "ycbvideo": "ycbv"}.get(key, key)
    if key not in _PAPER_SPLITS:
        raise ValueError(f"dataset_name={dataset_name!r}: unknown; expected one of {sorted(_PAPER_SPLITS)}")
    return _PAPER_SPLITS[key]
