"""One optimizer for a network with Stiefel-constrained and ordinary (Euclidean) parameters."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any, overload

import torch
from torch import Tensor

from cov2pose.spd.stiefel import StiefelParameter

__all__ = ["STIEFEL_METHODS", "MixedOptimizer"]

STIEFEL_METHODS = ("sgd", "adam")


def _is_stiefel(param: Tensor | tuple[str, Tensor]) -> bool:
    tensor = param[1] if isinstance(param, tuple) else param
    return isinstance(tensor, StiefelParameter)


class MixedOptimizer(torch.optim.Optimizer):
    """Riemannian steps for StiefelParameters, Adam for everything else (supplementary A).

    Each parameter group given is split into a Euclidean group (``group["stiefel"] is False``, stepped by
    a ``torch.optim.Adam`` with ``lr``, ``betas``, ``eps`` and L2 ``weight_decay``) and a Stiefel
    group (``group["stiefel"] is True``, ``group["lr"]`` set from ``stiefel_lr``) stepped by

        G_T = G - W sym(W^T G),   W <- qf(W - lr G_T)   with diag(R) > 0,

    the QR in float64 when ``qr_float64`` (``stiefel_method="sgd"``, the paper's). ``stiefel_method="adam"``
    steps them by Riemannian Adam instead (Becigneul & Ganea 2019, as ``geoopt.optim.RiemannianAdam`` on the
    Euclidean Stiefel manifold): with m and v moving averages of G_T and of its squared Frobenius norm,

        W <- qf(W - lr m_hat / (sqrt(v_hat) + eps)),   m <- proj_W(m)   (transport by projection),

    so that each step moves W by about ``lr`` in Frobenius norm whatever the gradient's scale: the random
    initial frame moves as much when the gradients are small, and one gradient spike moves it by at most
    (1 - beta1) / sqrt(1 - beta2) ~ 3 times that. Weight decay does not apply to Stiefel groups. Because both
    kinds of group keep their step size under ``"lr"``, every torch LR scheduler (``ReduceLROnPlateau``
    included) scales both. A group dict may carry its own ``"stiefel_lr"`` and ``"stiefel_method"``.

    The Adam owns no copy of anything: its groups are this optimizer's Euclidean group dicts and its state is
    this optimizer's state, so schedulers, ``state_dict`` and ``load_state_dict`` see one optimizer.
    """

    def __init__(
        self,
        params: Iterable[Tensor] | Iterable[dict[str, Any]],
        lr: float = 1e-4,
        stiefel_lr: float = 1e-2,
        betas: tuple[float, float] = (0.9, 0.999),
        weight_decay: float = 0.0,
        qr_float64: bool = True,
        eps: float = 1e-8,
        stiefel_method: str = "sgd",
    ) -> None:
        for name, value in (
            ("lr", lr),
            ("stiefel_lr", stiefel_lr),
            ("weight_decay", weight_decay),
            ("eps", eps),
        ):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"MixedOptimizer: {name} must be a finite number >= 0, got {value!r}")
        if len(betas) != 2 or not all(0.0 <= b < 1.0 for b in betas):
            raise ValueError(f"MixedOptimizer: betas must be two numbers in [0, 1), got {betas!r}")
        if stiefel_method not in STIEFEL_METHODS:
            raise ValueError(
                f"MixedOptimizer: stiefel_method must be one of {STIEFEL_METHODS}, got {stiefel_method!r}"
            )
        self._default_stiefel_lr = float(stiefel_lr)
        self._adam: torch.optim.Adam | None = None  # made with the first Euclidean group
        defaults = dict(
            lr=lr,
            betas=tuple(betas),
            eps=eps,
            weight_decay=weight_decay,
            qr_float64=qr_float64,
            stiefel=False,
            stiefel_method=stiefel_method,
        )
        super().__init__(params, defaults)

    def add_param_group(self, param_group: dict[str, Any]) -> None:
        """Add a group, split into its Euclidean and its Stiefel part (an empty part is not added)."""
        if not isinstance(param_group, dict):
            raise TypeError(f"param_group must be a dict, got {type(param_group).__name__}")
        params = param_group["params"]
        params = [params] if isinstance(params, Tensor) else params
        if isinstance(params, set):
            raise TypeError("MixedOptimizer: parameters must be an ordered collection, not a set")
        params = list(params)
        options = {k: v for k, v in param_group.items() if k not in ("params", "stiefel_lr", "stiefel")}
        euclidean = [p for p in params if not _is_stiefel(p)]
        stiefel = [p for p in params if _is_stiefel(p)]
        if euclidean or not stiefel:
            group = {**options, "params": euclidean, "stiefel": False}
            super().add_param_group(group)
            self._adopt(group)
        if stiefel:
            stiefel_lr = param_group.get("stiefel_lr", self._default_stiefel_lr)
            super().add_param_group({**options, "params": stiefel, "lr": stiefel_lr, "stiefel": True})

    def _adopt(self, group: dict[str, Any]) -> None:
        """Hand a Euclidean group (the same dict) to the Adam, which then shares this optimizer's state."""
        if self._adam is None:
            self._adam = torch.optim.Adam([group], lr=group["lr"])
        else:
            self._adam.add_param_group(group)
        self._adam.state = self.state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Also run by ``load_state_dict`` and unpickling, which make new group dicts: re-link the Adam."""
        super().__setstate__(state)
        self._adam = None
        for group in self.param_groups:
            if not group["stiefel"]:
                self._adopt(group)

    @overload
    def step(self, closure: None = None) -> None: ...
    @overload
    def step(self, closure: Callable[[], float]) -> float: ...

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            if group["stiefel"]:
                # a group saved before stiefel_method existed has no key: it was stepped by sgd
                adam = group.get("stiefel_method", "sgd") == "adam"
                (self._stiefel_adam_step if adam else self._stiefel_step)(group)
        if self._adam is not None:
            self._adam.step()
        return loss

    @staticmethod
    def _tangent_gradients(group: dict[str, Any]):
        """(param, its gradient projected on the tangent space) for each Stiefel parameter with a gradient."""
        for param in group["params"]:
            if param.grad is None:
                continue
            if param.grad.is_sparse:
                raise RuntimeError("MixedOptimizer does not support sparse gradients")
            yield param, param.manifold.proju(param, param.grad)

    def _stiefel_step(self, group: dict[str, Any]) -> None:
        for param, tangent in self._tangent_gradients(group):
            param.copy_(param.manifold.retr(param, -group["lr"] * tangent, float64=group["qr_float64"]))

    def _stiefel_adam_step(self, group: dict[str, Any]) -> None:
        beta1, beta2 = group["betas"]
        for param, tangent in self._tangent_gradients(group):
            state = self.state[param]
            if not state:
                state["step"] = 0
                state["exp_avg"] = torch.zeros_like(param)
                state["exp_avg_sq"] = torch.zeros((), dtype=param.dtype, device=param.device)
            state["step"] += 1
            state["exp_avg"].mul_(beta1).add_(tangent, alpha=1 - beta1)
            state["exp_avg_sq"].mul_(beta2).add_(tangent.pow(2).sum(), alpha=1 - beta2)
            mean = state["exp_avg"] / (1 - beta1 ** state["step"])
            scale = (state["exp_avg_sq"] / (1 - beta2 ** state["step"])).sqrt() + group["eps"]
            moved = param.manifold.retr(param, -group["lr"] * mean / scale, float64=group["qr_float64"])
            state["exp_avg"].copy_(param.manifold.proju(moved, state["exp_avg"]))
            param.copy_(moved)
