"""Scene layout: target poses over a view sphere and a depth range, distractors that partially occlude.

Sizes are set in the image: a target's apparent size is the diameter of its bounding sphere's projection
as a fraction of the image's shorter side, so a layout suits any image size and focal length.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import AfterValidator, Field, Strict
from scipy.spatial.transform import Rotation

from cov2pose._typed_config import Expect, Fraction, Number, Section


def _ordered(pair: tuple[float, float]) -> tuple[float, float]:
    if pair[0] > pair[1]:
        raise ValueError("expected a (low, high) range, low <= high")
    return pair


def _within(low: float, high: float, open_low: bool = False) -> Callable[[tuple], tuple]:
    def check(pair: tuple[float, float]) -> tuple[float, float]:
        if not (low < pair[0] if open_low else low <= pair[0]) or pair[1] > high:
            raise ValueError(f"expected a range within {'(' if open_low else '['}{low:g}, {high:g}]")
        return pair

    return check


Range = Annotated[
    tuple[Number, Number], Strict(False), AfterValidator(_ordered), Expect("a (low, high) range, low <= high")
]


class SceneConfig(Section):
    """What a scene may look like (the ``synth.scene`` settings). Angles in degrees; ranges are (low, high),
    sampled uniformly."""

    prefix: ClassVar[str] = "synth.scene"

    elevation: Annotated[Range, AfterValidator(_within(-90.0, 90.0))] = (-90.0, 90.0)
    """Where the camera sits on the object's view sphere, from the object's x-y plane towards +z:
    (-90, 90) is the full sphere, (0, 90) the upper hemisphere as in LINEMOD."""
    azimuth: Range = (0.0, 360.0)
    """The camera's angle about the object's z axis."""
    inplane: Range = (-180.0, 180.0)
    """Rotation about the viewing ray."""
    apparent_size: Annotated[Range, AfterValidator(_within(0.0, 1.0, open_low=True))] = (0.3, 0.55)
    """Projected bounding-sphere diameter over min(width, height), in (0, 1]."""
    max_target_overlap: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.25
    """How much two targets' projected discs may overlap (fraction of the sum of their radii)."""
    occluders: Annotated[int, Field(ge=0)] = 2
    """Distractor objects per image, each placed in front of a random target."""
    occluder_size: Range = (0.35, 0.7)
    """An occluder's apparent size over its target's."""
    occluder_offset: Range = (0.6, 1.2)
    """An occluder's centre from its target's centre, in target radii."""
    min_visib_fract: Fraction = 0.3
    """Occluders are re-drawn (and finally dropped) while a target is less visible than this."""
    noise_std: Range = (0.0, 6.0)
    """Gaussian sensor noise (of 255)."""
    blur_prob: Fraction = 0.3
    """Probability of a Gaussian blur."""
    blur_sigma: Range = (0.3, 1.0)
    """The blur's sigma in pixels."""
    ambient: Range = (0.25, 0.6)
    """Ambient light intensity."""
    diffuse: Range = (0.4, 0.9)
    """Diffuse light intensity."""
    light_elevation: Range = (0.0, 70.0)
    """Angle of the light above the viewing direction."""
    background: Literal["random", "fixed"] = "random"
    """"random": a new background per image; "fixed": one background behind every image (the
    fixed-background setting of the Figure 1 study)."""


@dataclass
class Placement:
    """Pose of one object: x_cam = R x_model + t (mm). For distractors R may include a scale."""

    index: int  # target: position in the object list; distractor: position in the distractor pool
    R: np.ndarray
    t: np.ndarray
    pixel: np.ndarray  # where the bounding-sphere centre projects
    radius_px: float  # projected bounding-sphere radius


def rotation_from_view(elevation: float, azimuth: float, inplane: float) -> np.ndarray:
    """Object-to-camera rotation of a camera on the view sphere looking at the object's origin.

    Angles in radians. The camera sits in direction d(elevation, azimuth) from the object; its optical
    axis (+z) points back along -d, the object's +z axis points up in the image (for |elevation| < 90
    degrees), and then the camera is rolled by ``inplane`` about its axis.
    """
    d = np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    z = -d
    # Image "up" (-y) follows the object's +z, so an upright object looks upright at inplane = 0; at the
    # poles, where +z is along the ray, the object's +x takes that role.
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_view = np.stack([x, y, z])  # rows: camera axes in object coordinates
    c, s = np.cos(inplane), np.sin(inplane)
    roll = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return roll @ R_view


def sample_rotation(rng: np.random.Generator, config: SceneConfig) -> np.ndarray:
    """Camera uniform over the allowed band of the view sphere, uniform azimuth and in-plane angle."""
    lo, hi = np.sin(np.radians(config.elevation))
    elevation = np.arcsin(rng.uniform(lo, hi))
    azimuth = np.radians(rng.uniform(*config.azimuth))
    inplane = np.radians(rng.uniform(*config.inplane))
    return rotation_from_view(elevation, azimuth, inplane)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (from a random unit quaternion)."""
    return Rotation.from_quat(rng.normal(size=4), scalar_first=True).as_matrix()


def _depth_for_radius(f: float, radius_mm: float, radius_px: float) -> float:
    # A sphere of radius r at distance z projects to a disc of radius f r / sqrt(z^2 - r^2) on the axis.
    return radius_mm * np.sqrt(1.0 + (f / radius_px) ** 2)


def place_targets(
    rng: np.random.Generator,
    centers: list[np.ndarray],
    radii: list[float],
    K: np.ndarray,
    width: int,
    height: int,
    config: SceneConfig,
) -> list[Placement]:
    """One pose per target, each fully inside the image, overlapping the others at most as allowed.

    A target that finds no free spot after some tries is shrunk (moved back) and tried again.
    """
    f = float(min(K[0, 0], K[1, 1]))
    Kinv = np.linalg.inv(K)
    placed: list[Placement] = []
    short_side = min(width, height)
    for index in rng.permutation(len(centers)):
        radius_px = rng.uniform(*config.apparent_size) * short_side / 2.0
        for _ in range(60):
            # Off-axis a sphere projects to an ellipse up to ~1/cos^2 larger: keep a margin for it.
            margin = 1.15 * radius_px + 2.0
            if 2 * margin >= min(width, height):
                radius_px *= 0.85
                continue
            found = None
            for _ in range(25):
                pixel = np.array(
                    [rng.uniform(margin, width - 1 - margin), rng.uniform(margin, height - 1 - margin)]
                )
                ok = all(
                    np.linalg.norm(pixel - p.pixel)
                    >= (1 - config.max_target_overlap) * (radius_px + p.radius_px)
                    for p in placed
                )
                if ok:
                    found = pixel
                    break
            if found is not None:
                break
            radius_px *= 0.85
        else:
            raise RuntimeError("could not lay out the targets in the image; lower apparent_size")
        depth = _depth_for_radius(f, radii[index], radius_px)
        R = sample_rotation(rng, config)
        ray = Kinv @ np.array([found[0], found[1], 1.0])
        center_cam = ray * (depth / ray[2])
        t = center_cam - R @ centers[index]
        placed.append(Placement(int(index), R, t, found, float(radius_px)))
    placed.sort(key=lambda p: p.index)
    return placed


def place_occluders(
    rng: np.random.Generator,
    targets: list[Placement],
    target_radii: list[float],
    pool_centers: list[np.ndarray],
    pool_radii: list[float],
    K: np.ndarray,
    count: int,
    config: SceneConfig,
    near: float = 20.0,
) -> list[Placement]:
    """``count`` distractors, each in front of a random target and partly covering it."""
    Kinv = np.linalg.inv(K)
    f = float(min(K[0, 0], K[1, 1]))
    occluders = []
    for _ in range(count):
        target = targets[int(rng.integers(len(targets)))]
        target_radius_mm = target_radii[target.index]
        z_target = _depth_for_radius(f, target_radius_mm, target.radius_px)
        pool_index = int(rng.integers(len(pool_centers)))
        radius_px = rng.uniform(*config.occluder_size) * target.radius_px
        angle = rng.uniform(0, 2 * np.pi)
        offset = rng.uniform(*config.occluder_offset) * target.radius_px
        pixel = target.pixel + offset * np.array([np.cos(angle), np.sin(angle)])
        # Entirely in front of the target's bounding sphere: depth + radius_mm <= z_target - target radius,
        # with radius_mm = radius_px * depth / f.
        z_max = (z_target - target_radius_mm) / (1.0 + radius_px / f)
        z_min = max(2.0 * near, 0.45 * z_max)
        if z_max <= z_min:
            continue
        depth = rng.uniform(z_min, z_max)
        radius_mm = radius_px * depth / f
        R = random_rotation(rng) * (radius_mm / pool_radii[pool_index])
        ray = Kinv @ np.array([pixel[0], pixel[1], 1.0])
        t = ray * (depth / ray[2]) - R @ pool_centers[pool_index]
        occluders.append(Placement(pool_index, R, t, pixel, float(radius_px)))
    return occluders
