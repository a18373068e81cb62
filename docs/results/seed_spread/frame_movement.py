"""How far training moved the SPD head's BiMap weights from their (seeded) initialisation.

    PYTHONPATH=src python docs/results/seed_spread/frame_movement.py /tmp/ss/study/runs/full/seed0 ...

Per run: each BiMap's relative change |W_end - W_init|_F / |W_init|_F, and for the product frame
P = W_1 ... W_L (N x 4) the share of the final frame's span inside the initial one, |P_init^T P_end|_F^2 / 4
(1: training kept the initial spatial weights' subspace; 4 / N = 0.083 at N = 48: unrelated frames).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

from cov2pose.engine.checkpoint import load_state_dict
from cov2pose.engine.config import load_config
from cov2pose.engine.training.run import build_network


def product(weights: list[torch.Tensor]) -> torch.Tensor:
    frame = weights[0]
    for w in weights[1:]:
        frame = frame @ w
    return frame


def movement(run_dir: Path) -> dict:
    cfg = load_config(run_dir / "config.yaml")
    model, _ = build_network(cfg)  # the seeded initial weights, as training drew them
    init = [b.weight.detach() for b in model.head.spdnet.bimap_layers]
    state, _ = load_state_dict(next(run_dir.glob("obj_*/last.safetensors")))
    end = [state[k] for k in sorted(k for k in state if "bimap_layers" in k and k.endswith("weight"))]
    p0, p1 = product(init), product([e.to(init[0].dtype) for e in end])
    return {
        "run": str(run_dir),
        "bimap_rel_change": [
            round(float((e - i).norm() / i.norm()), 4) for i, e in zip(init, end, strict=True)
        ],
        "frame_overlap": round(float((p0.mT @ p1).pow(2).sum() / p0.shape[-1]), 4),
    }


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(json.dumps(movement(Path(arg))), flush=True)
