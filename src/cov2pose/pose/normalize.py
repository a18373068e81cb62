"""Per-axis translation normalisation of supplementary A, eqs. (a)-(b):

    t_gt = (t_raw - t_min) / t_range          (normalize, training targets)
    t    = t' * t_range + t_min               (denormalize, predictions)

with t_min the low percentile and t_range = high percentile - low percentile of the training translations,
per axis. Percentiles (not min/max) keep a few outlier poses from squashing the useful range.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cov2pose._files import write_text_atomic

_FORMAT_VERSION = 1
ZERO_RANGE_POLICIES = ("raise", "unit")


class TranslationNormalizer:
    """Fit-once, fixed per-axis affine normalisation of translations; JSON-serialisable.

    Args:
        t_min, t_range: optional already known statistics (3 floats each); otherwise call :meth:`fit`.

    Example (percentiles 0 and 100: the plain min and max of three training translations):
        >>> import torch
        >>> train_t = torch.tensor([[0.0, -50.0, 400.0], [100.0, 50.0, 600.0], [20.0, 0.0, 500.0]])
        >>> norm = TranslationNormalizer(low_percentile=0, high_percentile=100).fit(train_t)  # (M, 3)
        >>> norm.normalize(torch.tensor([[50.0, 0.0, 500.0]]))  # torch or numpy, (..., 3)
        tensor([[0.5000, 0.5000, 0.5000]])
        >>> norm.denormalize(torch.tensor([[1.0, 0.0, 0.25]]))
        tensor([[100., -50., 450.]])
    """

    def __init__(self, t_min=None, t_range=None, low_percentile: float = 1.0, high_percentile: float = 99.0):
        self.low_percentile = float(low_percentile)
        self.high_percentile = float(high_percentile)
        self.t_min: np.ndarray | None = None
        self.t_range: np.ndarray | None = None
        if (t_min is None) != (t_range is None):
            raise ValueError("t_min and t_range: give both (3 values each) or neither")
        if t_min is not None:
            self.t_min = self._as_axis_vector(t_min, "t_min")
            self.t_range = self._as_axis_vector(t_range, "t_range")
            if not bool((self.t_range > 0).all()):
                raise ValueError(f"t_range: expected 3 positive values, got {self.t_range.tolist()}")

    @staticmethod
    def _as_axis_vector(x, name: str) -> np.ndarray:
        arr = np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x, dtype=np.float64)
        if arr.shape != (3,) or not np.isfinite(arr).all():
            raise ValueError(f"{name}: expected 3 finite values, got {arr.tolist()}")
        return arr

    @property
    def fitted(self) -> bool:
        return self.t_min is not None

    def fit(
        self,
        t,
        low_percentile: float | None = None,
        high_percentile: float | None = None,
        on_zero_range: str = "raise",
    ) -> TranslationNormalizer:
        """Compute t_min and t_range from training translations.

        Args:
            t: (M, 3) translations (torch or numpy), M >= 1.
            low_percentile, high_percentile: in [0, 100], low < high; default the constructor's (1, 99).
            on_zero_range: what to do for an axis whose percentile range is zero (e.g. every training
                object at the same depth): ``"raise"`` a ValueError naming the axis (default), or
                ``"unit"``: use range 1 for that axis, i.e. only subtract t_min there.

        Returns:
            self.
        """
        low = self.low_percentile if low_percentile is None else float(low_percentile)
        high = self.high_percentile if high_percentile is None else float(high_percentile)
        if not (0.0 <= low < high <= 100.0):
            raise ValueError(f"percentiles: expected 0 <= low < high <= 100, got low={low}, high={high}")
        if on_zero_range not in ZERO_RANGE_POLICIES:
            raise ValueError(f"on_zero_range: expected one of {ZERO_RANGE_POLICIES}, got {on_zero_range!r}")
        arr = np.asarray(t.detach().cpu() if isinstance(t, torch.Tensor) else t, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
            raise ValueError(f"t: expected shape (M, 3) with M >= 1, got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError("t: contains NaN or Inf")
        t_low = np.percentile(arr, low, axis=0)
        t_range = np.percentile(arr, high, axis=0) - t_low
        # relative tolerance: a range at round-off level of the values is no range at all
        tiny = 1e-12 * np.maximum(np.abs(arr).max(axis=0), 1.0)
        zero = t_range <= tiny
        if zero.any():
            if on_zero_range == "raise":
                axes = [a for a, z in zip("xyz", zero, strict=True) if z]
                raise ValueError(
                    f"t: zero {low}-{high} percentile range on axis {', '.join(axes)}; cannot normalise "
                    "(pass on_zero_range='unit' to use range 1 there)"
                )
            t_range = np.where(zero, 1.0, t_range)
        self.low_percentile, self.high_percentile = low, high
        self.t_min, self.t_range = t_low, t_range
        return self

    def _stats_like(self, x):
        if not self.fitted:
            raise RuntimeError("TranslationNormalizer: not fitted; call fit(t) or load() first")
        if isinstance(x, torch.Tensor):
            if x.shape[-1:] != (3,):
                raise ValueError(f"t: expected shape (..., 3), got {tuple(x.shape)}")
            dtype = x.dtype if x.is_floating_point() else torch.float32
            return (
                torch.as_tensor(self.t_min, dtype=dtype, device=x.device),
                torch.as_tensor(self.t_range, dtype=dtype, device=x.device),
            )
        arr = np.asarray(x)
        if arr.shape[-1:] != (3,):
            raise ValueError(f"t: expected shape (..., 3), got {arr.shape}")
        return self.t_min, self.t_range

    def normalize(self, t):
        """(t - t_min) / t_range, axis-wise; torch in -> torch (same dtype/device), numpy in -> numpy."""
        t_min, t_range = self._stats_like(t)
        return (t - t_min) / t_range

    def denormalize(self, t):
        """t * t_range + t_min, axis-wise; the inverse of :meth:`normalize`."""
        t_min, t_range = self._stats_like(t)
        return t * t_range + t_min

    def to_dict(self) -> dict[str, Any]:
        if self.t_min is None or self.t_range is None:
            raise RuntimeError("TranslationNormalizer: not fitted; nothing to serialise")
        return {
            "format_version": _FORMAT_VERSION,
            "t_min": [float(x) for x in self.t_min],
            "t_range": [float(x) for x in self.t_range],
            "low_percentile": self.low_percentile,
            "high_percentile": self.high_percentile,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TranslationNormalizer:
        if not isinstance(d, dict):
            raise ValueError(f"from_dict: expected a dict, got {type(d).__name__}")
        missing = [k for k in ("t_min", "t_range") if k not in d]
        if missing:
            raise ValueError(f"from_dict: missing keys {missing}; expected t_min, t_range (3 floats each)")
        return cls(
            t_min=d["t_min"],
            t_range=d["t_range"],
            low_percentile=d.get("low_percentile", 1.0),
            high_percentile=d.get("high_percentile", 99.0),
        )

    def save(self, path: str | os.PathLike) -> Path:
        """Write JSON atomically (temp file + rename), so an existing file is never left half-written."""
        return write_text_atomic(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> TranslationNormalizer:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"TranslationNormalizer.load: no such file {path}")
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"TranslationNormalizer.load: {path} is not valid JSON ({err})") from err
        return cls.from_dict(d)

    def __repr__(self) -> str:
        if self.t_min is None or self.t_range is None:
            return "TranslationNormalizer(unfitted)"
        t_min = ", ".join(f"{x:.6g}" for x in self.t_min)
        t_range = ", ".join(f"{x:.6g}" for x in self.t_range)
        return f"TranslationNormalizer(t_min=[{t_min}], t_range=[{t_range}])"


__all__ = ["TranslationNormalizer", "ZERO_RANGE_POLICIES"]
