"""The device a command runs on, checked before any work: one line that says what is missing."""

from __future__ import annotations

import os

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


ACCELERATORS = ("auto", "cpu", "gpu", "cuda", "mps")  # Lightning's others (tpu, hpu, ...) need extra packages


def check_accelerator(accelerator: str, what: str = "trainer.accelerator") -> None:
    """Refuse a Lightning accelerator cov2pose does not run on or this machine does not have (Lightning's own
    error is a traceback, a missing torch_xla for ``tpu``)."""
    if accelerator not in ACCELERATORS:
        raise ValueError(
            f"{what}={accelerator}: not an accelerator cov2pose trains on; expected one of "
            f"{', '.join(ACCELERATORS)}"
        )
    missing = (accelerator in ("gpu", "cuda") and not torch.cuda.is_available() and "CUDA") or (
        accelerator == "mps" and not torch.backends.mps.is_available() and "MPS"
    )
    if missing:
        raise ValueError(
            f"{what}={accelerator}: no {missing} device is available; use {what}=cpu (or auto, which picks "
            "a GPU when there is one)"
        )


def check_cpu_devices(accelerator: str, devices: int | str, what: str = "trainer.devices") -> None:
    """On the CPU each Lightning device is one training process: refuse more of them than the CPU cores
    this process may use (they would only contend for the cores, and DDP would start silently)."""
    on_cpu = accelerator == "cpu" or (
        accelerator == "auto" and not torch.cuda.is_available() and not torch.backends.mps.is_available()
    )
    if not on_cpu or not isinstance(devices, int) or isinstance(devices, bool) or devices <= 1:
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if devices > cores:
        raise ValueError(
            f"{what}={devices}: training on the CPU, where each device is one process, and this machine "
            f"has {cores} CPU core(s); use {what}=1 (one process uses every core) or at most {cores}"
        )
