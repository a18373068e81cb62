"""The device a command runs on, checked before any work: one line that says what is missing."""

from __future__ import annotations

import torch

KNOWN = "cpu, cuda, cuda:N or mps"


def resolve_device(name: str | torch.device, what: str = "--device") -> torch.device:
    """``torch.device(name)`` if this machine has it, else ValueError naming ``what`` and ``name``."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(f"{what} {name}: not a device; expected {KNOWN}") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"{what} {name}: no CUDA device is available (torch.cuda.is_available() is False); "
                f"use {what} cpu"
            )
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise ValueError(
                f"{what} {name}: this machine has {count} CUDA device(s), cuda:0 to cuda:{count - 1}"
            )
    elif device.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"{what} {name}: no MPS device is available; use {what} cpu")
    elif device.type != "cpu":
        raise ValueError(f"{what} {name}: device type {device.type!r} is not supported; expected {KNOWN}")
    return device


def check_accelerator(accelerator: str, what: str = "trainer.accelerator") -> None:
    """Refuse a Lightning accelerator this machine does not have (Lightning's own error is a traceback)."""
    missing = (accelerator in ("gpu", "cuda") and not torch.cuda.is_available() and "CUDA") or (
        accelerator == "mps" and not torch.backends.mps.is_available() and "MPS"
    )
    if missing:
        raise ValueError(
            f"{what}={accelerator}: no {missing} device is available; use {what}=cpu (or auto, which picks "
            "a GPU when there is one)"
        )
