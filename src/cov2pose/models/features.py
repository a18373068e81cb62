"""Running a frozen feature extractor (a backbone, or its frozen prefix) over the images of a dataset."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, Subset


def _stack_images(samples: list[dict]) -> Tensor:
    return torch.stack([sample["image"] for sample in samples])


@torch.no_grad()
def extract_features(
    extractor: Callable[[Tensor], Tensor],
    dataset: Dataset,
    batch_size: int = 16,
    indices: Sequence[int] | None = None,
    progress: bool = True,
    dtype: torch.dtype = torch.float32,
) -> Tensor:
    """``extractor(images)`` of every sample of ``dataset`` (or of ``indices``, in that order), in ``dtype``.

    Samples are dicts whose ``"image"`` is the network input (3, H, W). An ``nn.Module`` extractor runs in
    eval mode (no dropout, fixed BatchNorm statistics) and gets its previous mode back afterwards. Each batch
    is written into one tensor allocated at the first batch, so the peak memory is the result and one batch
    (a list of float32 batches and their concatenation needed 4x a float16 result: 38 GB for the 9.4 GB
    cache of the stem's output of 12,000 images).
    """
    from tqdm.auto import tqdm

    subset = dataset if indices is None else Subset(dataset, list(indices))
    if len(subset) == 0:  # type: ignore[arg-type]
        raise ValueError("extract_features: the dataset has no samples")
    module = extractor if isinstance(extractor, torch.nn.Module) else None
    was_training = module.training if module is not None else False
    if module is not None:
        module.eval()
    loader = DataLoader(subset, batch_size=batch_size, shuffle=False, collate_fn=_stack_images)
    features: Tensor | None = None
    start = 0
    try:
        for images in tqdm(loader, desc="backbone features", unit="batch", disable=not progress, leave=False):
            batch = extractor(images)
            if features is None:
                features = torch.empty((len(subset), *batch.shape[1:]), dtype=dtype)  # type: ignore[arg-type]
            features[start : start + len(batch)] = batch
            start += len(batch)
    finally:
        if module is not None:
            module.train(was_training)
    assert features is not None and start == len(features)
    return features
