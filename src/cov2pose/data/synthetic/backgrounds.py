"""Random backgrounds: multi-octave value noise, colour gradients, textures, with random shapes on top.

Everything is drawn from the numpy Generator passed in, so a background is a function of its seed.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

# Texture images shipped with pybullet_data (relative paths); missing ones are skipped.
_TEXTURE_FILES = (
    "checker_grid.jpg",
    "tex256.png",
    "table/table.png",
    "tray/tray.jpg",
    "domino/domino.jpg",
    "laikago/laikago_tex.jpg",
    "roboschool/models_outdoor/stadium/stadium_grass.jpg",
    "racecar/meshes/wheel.jpg",
    "jenga/jenga.png",
)


def load_background_textures(max_side: int = 512) -> list[np.ndarray]:
    """RGB uint8 texture images from pybullet_data, each shrunk to at most ``max_side`` pixels."""
    try:
        import pybullet_data
    except ImportError:  # pragma: no cover - pybullet is a dependency
        return []
    root = Path(pybullet_data.getDataPath())
    textures = []
    for relative in _TEXTURE_FILES:
        image = cv2.imread(str(root / relative), cv2.IMREAD_COLOR)
        if image is None:
            continue
        scale = max_side / max(image.shape[:2])
        if scale < 1:
            image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        textures.append(np.ascontiguousarray(image[..., ::-1]))
    return textures


def _random_color(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0, 255, size=3)


def value_noise(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """(H, W, 3) float32 in [0, 255]: a few octaves of smooth noise mapped between two random colours."""
    field = np.zeros((height, width), np.float32)
    amplitude, total = 1.0, 0.0
    cells = int(rng.integers(2, 6))
    for _ in range(int(rng.integers(2, 5))):
        grid = rng.random((cells + 1, int(cells * width / height) + 1)).astype(np.float32)
        field += amplitude * cv2.resize(grid, (width, height), interpolation=cv2.INTER_CUBIC)
        total += amplitude
        amplitude *= 0.5
        cells *= 2
    field = np.clip(field / total, 0, 1)[..., None]
    a, b = _random_color(rng), _random_color(rng)
    return (a + (b - a) * field).astype(np.float32)


def gradient(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """(H, W, 3) float32: a linear colour gradient in a random direction."""
    angle = rng.uniform(0, 2 * np.pi)
    xs = np.linspace(-0.5, 0.5, width, dtype=np.float32)[None, :]
    ys = np.linspace(-0.5, 0.5, height, dtype=np.float32)[:, None] * (height / width)
    ramp = np.clip(np.cos(angle) * xs + np.sin(angle) * ys + 0.5, 0, 1)[..., None]
    a, b = _random_color(rng), _random_color(rng)
    return (a + (b - a) * ramp).astype(np.float32)


def textured(rng: np.random.Generator, width: int, height: int, textures: list[np.ndarray]) -> np.ndarray:
    """(H, W, 3) float32: a random texture, rotated, scaled, tiled and colour-jittered."""
    if not textures:
        return value_noise(rng, width, height)
    image = textures[int(rng.integers(len(textures)))]
    h, w = image.shape[:2]
    scale = rng.uniform(0.5, 2.5) * max(width, height) / max(h, w)
    M = cv2.getRotationMatrix2D((w / 2, h / 2), rng.uniform(0, 360), scale)
    M[:, 2] += (width / 2 - w / 2, height / 2 - h / 2)
    out = cv2.warpAffine(image, M, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    gain = rng.uniform(0.6, 1.3, size=3).astype(np.float32)
    return np.clip(out.astype(np.float32) * gain, 0, 255)


def add_shapes(rng: np.random.Generator, image: np.ndarray, count: int) -> np.ndarray:
    """Draw ``count`` random filled rectangles, ellipses and thick lines onto image (in place)."""
    height, width = image.shape[:2]
    size = max(width, height)
    for _ in range(count):
        color = tuple(float(c) for c in _random_color(rng))
        kind = int(rng.integers(3))
        cx, cy = int(rng.integers(width)), int(rng.integers(height))
        if kind == 0:
            half_w, half_h = (rng.uniform(0.02, 0.2, size=2) * size).astype(int)
            cv2.rectangle(image, (cx - half_w, cy - half_h), (cx + half_w, cy + half_h), color, -1)
        elif kind == 1:
            axes = tuple(int(a) for a in rng.uniform(0.02, 0.15, size=2) * size)
            cv2.ellipse(image, (cx, cy), axes, rng.uniform(0, 180), 0, 360, color, -1)
        else:
            end = (int(rng.integers(width)), int(rng.integers(height)))
            cv2.line(image, (cx, cy), end, color, int(rng.integers(2, max(3, size // 40))))
    return image


def random_background(
    rng: np.random.Generator, width: int, height: int, textures: list[np.ndarray] | None = None
) -> np.ndarray:
    """(H, W, 3) uint8 RGB background of a random kind, with random shapes on half of them.

    The smooth part is made at half resolution and upsampled (4x cheaper; it is smooth anyway); the
    shapes are drawn at full resolution so their edges stay sharp.
    """
    small_w, small_h = max(1, (width + 1) // 2), max(1, (height + 1) // 2)
    kind = int(rng.integers(3))
    if kind == 0:
        small = value_noise(rng, small_w, small_h)
    elif kind == 1:
        small = gradient(rng, small_w, small_h)
    else:
        small = textured(rng, small_w, small_h, textures or [])
    small = np.clip(small, 0, 255).astype(np.uint8)
    image = cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)
    if rng.random() < 0.5:
        add_shapes(rng, image, int(rng.integers(1, 9)))
    return image
