"""Mutations of one file of a valid BOP dataset, drawn by hypothesis: the malformed inputs that the readers
and the commands must either read exactly as before or refuse with one line naming the file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from hypothesis import strategies as st
from PIL import Image


def _leaves(content, path=()):
    """Paths of every number, and of every list of numbers, in a JSON document."""
    if isinstance(content, dict):
        for key, value in content.items():
            yield from _leaves(value, (*path, key))
    elif isinstance(content, list):
        if content and all(isinstance(x, (int, float)) for x in content):
            yield (*path,)
        for i, value in enumerate(content):
            yield from _leaves(value, (*path, i))
    elif isinstance(content, (int, float)) and not isinstance(content, bool):
        yield (*path,)


def _get(content, path):
    for key in path:
        content = content[key]
    return content


def _set(content, path, value):
    if not path:
        return value
    _get(content, path[:-1])[path[-1]] = value
    return content


def _mutate_json(path: Path, kind: str, data) -> None:
    content = json.loads(path.read_text())
    leaves = list(_leaves(content))
    if not leaves:
        content = {"not": "the expected layout"}
    else:
        leaf = leaves[data.draw(st.integers(0, len(leaves) - 1), label="leaf")]
        value = _get(content, leaf)
        if kind == "wrong type":
            content = _set(content, leaf, data.draw(st.sampled_from(["x", None, {"a": 1}, True, [[1, 2]]])))
        elif kind == "non-finite":
            bad = data.draw(st.sampled_from([math.nan, math.inf, -math.inf]))
            content = _set(content, leaf, [bad] * len(value) if isinstance(value, list) else bad)
        elif kind == "wrong shape":
            shaped = value[:-1] if isinstance(value, list) and data.draw(st.booleans()) else None
            content = _set(
                content,
                leaf,
                shaped
                if shaped is not None
                else ([value, 0] if not isinstance(value, list) else [*value, 0.5]),
            )
    path.write_text(json.dumps(content))


def _mutate_gt(path: Path, kind: str, data) -> None:
    content = json.loads(path.read_text())
    im = data.draw(st.sampled_from(sorted(content)), label="image")
    gt = data.draw(st.integers(0, len(content[im]) - 1), label="gt")
    entry = content[im][gt]
    if kind == "invalid rotation":
        R = np.reshape(entry["cam_R_m2c"], (3, 3))
        R = data.draw(
            st.sampled_from(
                [1.05 * R, R @ np.diag([1, 1, -1]), np.outer(R[:, 0], R[:, 0]), np.zeros((3, 3))]
            ),
            label="rotation",
        )
        entry["cam_R_m2c"] = R.reshape(-1).tolist()
    else:  # behind the camera
        entry["cam_t_m2c"][2] = data.draw(st.sampled_from([0.0, -entry["cam_t_m2c"][2]]), label="t_z")
    path.write_text(json.dumps(content))


def mutate(root: Path, kind: str, data) -> Path:
    """Apply one mutation of ``kind`` to a file of ``root`` drawn by hypothesis; returns the file."""
    files = sorted(p for p in root.rglob("*") if p.is_file())
    candidates = {
        "missing": files,
        "empty": files,
        "truncated": files,
        "wrong type": [p for p in files if p.suffix == ".json"],
        "non-finite": [p for p in files if p.suffix in (".json", ".ply")],
        "wrong shape": [p for p in files if p.suffix == ".json"],
        "invalid rotation": [p for p in files if p.name == "scene_gt.json"],
        "behind the camera": [p for p in files if p.name == "scene_gt.json"],
        "invalid camera": [p for p in files if p.name == "scene_camera.json"],
        "wrong image size": [p for p in files if p.suffix in (".png", ".jpg")],
    }[kind]
    path = data.draw(st.sampled_from(candidates), label="file")
    if kind == "missing":
        path.unlink()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        raw = path.read_bytes()
        path.write_bytes(raw[: data.draw(st.integers(1, len(raw) - 1), label="keep bytes")])
    elif kind == "non-finite" and path.suffix == ".ply":
        lines = path.read_text().splitlines()
        start = lines.index("end_header") + 1
        row = data.draw(st.integers(start, start + 7), label="vertex")
        lines[row] = "nan " + " ".join(lines[row].split()[1:])
        path.write_text("\n".join(lines) + "\n")
    elif kind in ("invalid rotation", "behind the camera"):
        _mutate_gt(path, kind, data)
    elif kind == "invalid camera":
        content = json.loads(path.read_text())
        im = data.draw(st.sampled_from(sorted(content)), label="image")
        K = np.reshape(content[im]["cam_K"], (3, 3))
        content[im]["cam_K"] = (
            data.draw(
                st.sampled_from(
                    [
                        np.zeros((3, 3)),
                        K * [[1, 1, 1], [1, -1, 1], [1, 1, 1]],
                        K * [[1, 1, 1], [1, 1, 1], [0, 0, 0]],
                    ]
                )
            )
            .reshape(-1)
            .tolist()
        )
        path.write_text(json.dumps(content))
    elif kind == "wrong image size":
        with Image.open(path) as im:
            mode, (w, h) = im.mode, im.size
        Image.new(mode, (w + data.draw(st.integers(1, 5), label="wider"), h)).save(path, format=im.format)
    else:
        _mutate_json(path, kind, data)
    return path


KINDS = [
    "missing",
    "empty",
    "truncated",
    "wrong type",
    "non-finite",
    "wrong shape",
    "invalid rotation",
    "behind the camera",
    "invalid camera",
    "wrong image size",
]
