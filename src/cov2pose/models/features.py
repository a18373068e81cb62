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
) -> Tensor:
    """``extractor(images)`` of every sample of ``dataset`` (or of ``indices``, in that order), float32.

    Samples are dicts whose ``"image"`` is the network input (3, H, W). An ``nn.Module`` extractor runs in
    eval mode (no dropout, fixed BatchNorm statistics) and gets its previous mode back afterwards.
    """
    from tqdm.auto import tqdm

    module = extractor if isinstance(extractor, torch.nn.Module) else None
    was_training = module.training if module is not None else False
    if module is not None:
        module.eval()
    subset = dataset if indices is None else Subset(dataset, list(indices))
    loader = DataLoader(subset, batch_size=batch_size, shuffle=False, collate_fn=_stack_images)
    try:
        chunks = [
            extractor(images).float().contiguous()
            for images in tqdm(
                loader, desc="backbone features", unit="batch", disable=not progress, leave=False
            )
        ]
    finally:
        if module is not None:
            module.train(was_training)
    return torch.cat(chunks).contiguous()
