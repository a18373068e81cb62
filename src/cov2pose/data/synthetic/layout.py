"""Scene layout: target poses over a view sphere and a depth range, distractors that partially occlude.

Sizes are set in the image: a target's apparent size is the diameter of its bounding sphere's projection
as a fraction of the image's shorter side, so a layout suits any image size and focal length.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass
class SceneConfig:
    """What a scene may look like. Angles in degrees; ranges are (low, high), sampled uniformly.

    elevation/azimuth: where the camera sits on the object's view sphere (elevation from the object's
    x-y plane towards +z; (-90, 90) is the full sphere, e.g. (0, 90) the upper hemisphere as in LINEMOD);
    inplane: rotation about the viewing ray. apparent_size: projected bounding-sphere diameter over
    min(width, height). max_target_overlap: how much two targets' projected discs may overlap (fraction
    of the sum of their radii). occluders: distractor objects per image; each is placed in front of a
    random target with apparent size occluder_size times that target's and its centre occluder_offset
    target radii from the target's centre. min_visib_fract: occluders are re-drawn (and finally dropped)
    while a target is less visible than this. noise_std: Gaussian sensor noise (of 255); blur_prob,
    blur_sigma: Gaussian blur in pixels; ambient, diffuse: light intensities; light_elevation: angle of
    the light above the viewing direction. background: "random" (a new one per image) or "fixed" (one
    background behind every image: the fixed-background setting of the Figure 1 study).
    """

    elevation: tuple[float, float] = (-90.0, 90.0)
    azimuth: tuple[float, float] = (0.0, 360.0)
    inplane: tuple[float, float] = (-180.0, 180.0)
    apparent_size: tuple[float, float] = (0.3, 0.55)
    max_target_overlap: float = 0.25
    occluders: int = 2
    occluder_size: tuple[float, float] = (0.35, 0.7)
    occluder_offset: tuple[float, float] = (0.6, 1.2)
    min_visib_fract: float = 0.3
    noise_std: tuple[float, float] = (0.0, 6.0)
    blur_prob: float = 0.3
    blur_sigma: tuple[float, float] = (0.3, 1.0)
    ambient: tuple[float, float] = (0.25, 0.6)
    diffuse: tuple[float, float] = (0.4, 0.9)
    light_elevation: tuple[float, float] = (0.0, 70.0)
    background: str = "random"  # "random": a new background per image; "fixed": one for every image

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (tuple, list)):
                value = tuple(float(v) for v in value)
                if len(value) != 2 or not all(np.isfinite(value)) or value[0] > value[1]:
                    raise ValueError(f"scene setting {f.name} must be a (low, high) range, got {value}")
                setattr(self, f.name, value)
        if not -90 <= self.elevation[0] <= self.elevation[1] <= 90:
            raise ValueError(f"elevation must lie in [-90, 90] degrees, got {self.elevation}")
        if not 0 < self.apparent_size[0] <= self.apparent_size[1] <= 1:
            raise ValueError(f"apparent_size must lie in (0, 1], got {self.apparent_size}")
        if isinstance(self.occluders, bool) or int(self.occluders) != self.occluders or self.occluders < 0:
            raise ValueError(f"occluders must be a non-negative integer, got {self.occluders!r}")
        self.occluders = int(self.occluders)
        if not 0 <= self.max_target_overlap < 1:
            raise ValueError(f"max_target_overlap must lie in [0, 1), got {self.max_target_overlap}")
        if not 0 <= self.min_visib_fract <= 1 or not 0 <= self.blur_prob <= 1:
            raise ValueError("min_visib_fract and blur_prob must lie in [0, 1]")
        if self.background not in ("random", "fixed"):
            raise ValueError(f"background must be 'random' or 'fixed', got {self.background!r}")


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
