"""Symmetries of a textured or coloured mesh, in BOP's ``models_info.json`` form.

A rigid motion S is a symmetry when it maps the surface onto itself *and* every surface point lands where
the surface has the same colour: then no image can tell pose (R, t) from (R, t) S. BOP stores them as
``symmetries_continuous: [{"axis": [x, y, z], "offset": [x, y, z]}]`` (rotation by any angle about the
axis through the offset point) and ``symmetries_discrete: [[16 numbers]]`` (row-major 4 x 4 model-frame
transforms, identity excluded).

Detection tests rotations about candidate axes (the principal axes of the surface and the model axes,
through the surface centroid): a rotation is a symmetry when every transformed surface sample has a
sample of the original surface within ``tolerance`` x diameter, of a colour within ``color_tolerance``.
For a textured mesh (:func:`model_symmetries`) the colours are those of the texture smoothed at that match
radius: a fine print alike on two faces (a cereal box printed alike front and back) then passes, where
texel by texel it would differ between any two samples; a print differing at a coarser scale still breaks.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

SYMMETRY_STATEMENTS = "detect, none, continuous:AXIS or discrete:AXIS:ORDER (AXIS one of x, y, z)"
# Rotation orders tried for discrete symmetries about each candidate axis.
DISCRETE_ORDERS = (2, 3, 4, 5, 6, 8)
# Angles (degrees) a continuous symmetry must pass: irrational-looking ones so that no discrete order
# up to 8 passes them all by chance.
CONTINUOUS_TEST_ANGLES = (23.0, 77.0, 131.0, 199.0)


@dataclass
class SurfaceSamples:
    """Points on a surface (P, 3) with their colours (P, 3) in [0, 1] (constant where untextured)."""

    points: np.ndarray
    colors: np.ndarray
    centroid: np.ndarray  # area-weighted centroid of the surface: on every symmetry axis

    @property
    def diameter(self) -> float:
        return float(np.linalg.norm(np.ptp(self.points, axis=0)))


def sample_surface(vertices, faces, colors=None, uv=None, texture=None, count=4000, seed=0) -> SurfaceSamples:
    """Area-uniform samples of a triangle mesh with their colours.

    colors: (V, 3) vertex colours in [0, 1]; uv (V, 2) + texture (H, W, 3) uint8: a texture (OpenGL uv,
    row 0 of ``texture`` at the top, v = 1). Without either the surface is one colour.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    face = rng.choice(len(f), size=count, p=areas / areas.sum())
    a, b = rng.random((2, count))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    weights = np.stack([1 - a - b, a, b], axis=1)  # barycentric
    points = np.einsum("pk,pkd->pd", weights, tri[face])
    if texture is not None and uv is not None:
        tex_uv = np.einsum("pk,pkd->pd", weights, np.asarray(uv, dtype=np.float64)[f[face]])
        h, w = texture.shape[:2]
        col = np.clip(np.round(tex_uv[:, 0] % 1.0 * (w - 1)), 0, w - 1).astype(int)
        row = np.clip(np.round((1.0 - tex_uv[:, 1] % 1.0) * (h - 1)), 0, h - 1).astype(int)
        sample_colors = np.asarray(texture, dtype=np.float64)[row, col, :3] / 255.0
    elif colors is not None:
        sample_colors = np.einsum("pk,pkd->pd", weights, np.asarray(colors, dtype=np.float64)[f[face], :3])
    else:
        sample_colors = np.ones((count, 3))
    centroid = (areas[:, None] * tri.mean(axis=1)).sum(axis=0) / areas.sum()
    return SurfaceSamples(points, sample_colors, centroid)


def match_radius(samples: SurfaceSamples, tolerance: float = 0.01, tree: cKDTree | None = None) -> float:
    """How far from a moved sample :func:`is_symmetry` looks for its match: ``tolerance`` x diameter plus
    twice the median sample spacing (sampling leaves gaps of about that size)."""
    tree = tree or cKDTree(samples.points)
    spacing = float(np.median(np.asarray(tree.query(samples.points, k=2)[0])[:, 1]))
    return tolerance * samples.diameter + 2.0 * spacing


def texture_at_match_scale(texture: np.ndarray, uv, vertices, faces, radius: float) -> np.ndarray:
    """``texture`` low-passed to the scale at which colours are compared: a Gaussian of sigma ``radius``
    on the surface, in texture pixels at the surface's median (area-weighted) pixels per model unit; the
    result may have fewer texels than ``texture`` (a uv map reads it alike).

    A moved sample is matched with samples up to ``radius`` away. On a fine print the colour changes over
    that distance, so unsmoothed even an exact symmetry of the print (a box printed alike front and back)
    fails the colour test; smoothed, print differences finer than that scale no longer count."""
    import cv2

    v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    t = np.asarray(uv, dtype=np.float64)[np.asarray(faces)] * [texture.shape[1], texture.shape[0]]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    duv1, duv2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    pixels = 0.5 * np.abs(duv1[:, 0] * duv2[:, 1] - duv1[:, 1] * duv2[:, 0])
    mapped = (area > 0) & (pixels > 0)
    if not mapped.any():
        return texture
    ratio, weight = np.sqrt(pixels[mapped] / area[mapped]), area[mapped]
    order = np.argsort(ratio)  # the area-weighted median of the texels per unit
    per_unit = float(ratio[order][np.searchsorted(np.cumsum(weight[order]), 0.5 * weight.sum())])
    sigma = max(radius * per_unit, 1e-3)
    # the blur removes what a coarser texture lacks: shrink it to ~3 texels per sigma first (uv lookups
    # are relative, so the smaller texture maps alike) and a wide blur stays cheap on a large texture
    shrink = min(1.0, 3.0 / sigma)
    if shrink < 1.0:
        size = (max(1, round(texture.shape[1] * shrink)), max(1, round(texture.shape[0] * shrink)))
        texture, sigma = cv2.resize(texture, size, interpolation=cv2.INTER_AREA), sigma * shrink
    return cv2.GaussianBlur(texture, (0, 0), sigmaX=sigma)


def is_symmetry(
    samples: SurfaceSamples,
    R: np.ndarray,
    t: np.ndarray,
    tolerance: float = 0.01,
    color_tolerance: float = 0.1,
    tree: cKDTree | None = None,
) -> bool:
    """Whether x -> R x + t maps the sampled surface onto itself, colours included."""
    tree = tree or cKDTree(samples.points)
    moved = samples.points @ np.asarray(R).T + np.asarray(t)
    distance, index = tree.query(moved, k=8)
    close = distance <= match_radius(samples, tolerance, tree)
    color_gap = np.abs(samples.colors[index] - samples.colors[:, None, :]).max(axis=-1)
    matched = np.any(close & (color_gap <= color_tolerance), axis=1)
    # colour edges, where sampling and interpolation blur colours, may miss: allow 1% of the surface
    return bool(np.mean(matched) >= 0.99)


def candidate_axes(points: np.ndarray) -> list[np.ndarray]:
    """Unit axes worth testing: the model's x, y, z and the principal axes of the points whose moment
    differs from the others' (in a degenerate eigenspace the eigenvectors are arbitrary), deduplicated."""
    centred = points - points.mean(axis=0)
    values, vectors = np.linalg.eigh(centred.T @ centred / len(points))
    axes = list(np.eye(3))
    for k in range(3):
        others = np.delete(values, k)
        if np.min(np.abs(others - values[k])) <= 0.05 * values.max():
            continue
        axis = vectors[:, k] / np.linalg.norm(vectors[:, k])
        if all(abs(float(axis @ a)) < 0.98 for a in axes):  # within ~11 degrees: the same axis
            axes.append(axis)
    return axes


def _perpendicular(axis: np.ndarray) -> np.ndarray:
    helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
    normal = np.cross(axis, helper)
    return normal / np.linalg.norm(normal)


def _rotation_about(axis: np.ndarray, degrees: float, center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = Rotation.from_rotvec(np.radians(degrees) * axis).as_matrix()
    return R, center - R @ center


def detect_symmetries(samples: SurfaceSamples, tolerance: float = 0.01, color_tolerance: float = 0.1) -> dict:
    """BOP ``symmetries_continuous`` / ``symmetries_discrete`` entries of the sampled surface (may be empty).

    Discrete symmetries are closed under composition and exclude the identity and, for an axis of
    continuous symmetry, the rotations about that axis (the continuous entry covers them).
    """
    tree = cKDTree(samples.points)

    def passes(motion: tuple[np.ndarray, np.ndarray]) -> bool:
        R, t = motion
        return is_symmetry(samples, R, t, tolerance, color_tolerance, tree)

    center = samples.centroid
    continuous: list[dict[str, list[float]]] = []
    discrete: list[tuple[np.ndarray, np.ndarray]] = []
    for axis in candidate_axes(samples.points):
        if all(passes(_rotation_about(axis, angle, center)) for angle in CONTINUOUS_TEST_ANGLES):
            axis = _canonical_sign(axis)
            continuous.append({"axis": _rounded(axis), "offset": _rounded(center)})
            # one half turn about a perpendicular axis stands for all of them (they differ by the axis')
            flip = _rotation_about(_perpendicular(axis), 180.0, center)
            discrete += [flip] if passes(flip) else []
        else:
            turns = [_rotation_about(axis, 360.0 / order, center) for order in DISCRETE_ORDERS]
            discrete += [turn for turn in turns if passes(turn)]
    axes = [np.asarray(c["axis"]) for c in continuous]
    kept = _modulo_continuous(_close_group(discrete), axes)
    result: dict[str, list[dict[str, list[float]]] | list[list[float]]] = {}
    if continuous:
        result["symmetries_continuous"] = continuous
    if kept:
        result["symmetries_discrete"] = [_as_bop_matrix(R, t) for R, t in kept]
    return result


def _close_group(generators: list[tuple[np.ndarray, np.ndarray]], limit: int = 48) -> list:
    """All non-identity products of the generators (rigid motions as (R, t)), up to ``limit`` elements."""
    elements = [(np.eye(3), np.zeros(3))]
    frontier = list(generators)
    while frontier and len(elements) < limit:
        R, t = frontier.pop()
        if any(np.allclose(R, R2, atol=2e-2) for R2, _ in elements):
            continue
        elements.append((R, t))
        frontier += [(R @ R2, R @ t2 + t) for R2, t2 in itertools.chain(elements, generators)]
    return elements[1:]


def _modulo_continuous(elements: list, axes: list[np.ndarray]) -> list:
    """One element per class of motions that differ by a rotation about a continuous axis, none of the
    identity's class: the continuous entries already stand for the rest."""
    kept: list = []
    for R, t in elements:
        if not any(_fixes_an_axis(K.T @ R, axes) for K in [np.eye(3), *(K for K, _ in kept)]):
            kept.append((R, t))
    return kept


def _fixes_an_axis(R: np.ndarray, axes: list[np.ndarray]) -> bool:
    """Whether the rotation R is a rotation about one of ``axes``."""
    return any(np.allclose(R @ a, a, atol=2e-2) for a in axes)


def _canonical_sign(axis: np.ndarray) -> np.ndarray:
    index = int(np.argmax(np.abs(axis)))
    return axis if axis[index] > 0 else -axis


def _rounded(x: np.ndarray) -> list[float]:
    return [round(float(v), 6) + 0.0 for v in x]


def _as_bop_matrix(R: np.ndarray, t: np.ndarray) -> list[float]:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return _rounded(T.reshape(16))


def stated_symmetries(statement: str, center) -> dict | None:
    """BOP symmetry entries of a statement, about a model axis through ``center``; None for "detect".

    "none" -> {}; "continuous:z" -> rotation by any angle about z; "discrete:z:4" -> the quarter turns about
    z. Raises ValueError naming the statement if it is none of these.
    """
    parts = str(statement).strip().lower().split(":")
    axes = {"x": np.eye(3)[0], "y": np.eye(3)[1], "z": np.eye(3)[2]}
    center = np.asarray(center, dtype=np.float64)
    if parts == ["detect"]:
        return None
    if parts == ["none"]:
        return {}
    if len(parts) == 2 and parts[0] == "continuous" and parts[1] in axes:
        return {"symmetries_continuous": [{"axis": _rounded(axes[parts[1]]), "offset": _rounded(center)}]}
    if len(parts) == 3 and parts[0] == "discrete" and parts[1] in axes and parts[2].isdigit():
        order = int(parts[2])
        if order >= 2:
            turns = [_rotation_about(axes[parts[1]], 360.0 * k / order, center) for k in range(1, order)]
            return {"symmetries_discrete": [_as_bop_matrix(R, t) for R, t in turns]}
    raise ValueError(f"symmetry {statement!r}: expected {SYMMETRY_STATEMENTS}")


def model_symmetries(mesh, statement: str = "detect", declared: dict | None = None) -> dict:
    """The symmetries to write for a mesh: stated ones, or the declared ones, or those detected."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    stated = stated_symmetries(statement, (vertices.min(axis=0) + vertices.max(axis=0)) / 2.0)
    if stated is not None:
        return stated
    if declared:
        return declared
    samples = sample_surface(vertices, mesh.faces, mesh.colors, mesh.uv, mesh.texture)
    if mesh.texture is not None and mesh.uv is not None:  # the same points, colours at the test's scale
        texture = texture_at_match_scale(mesh.texture, mesh.uv, vertices, mesh.faces, match_radius(samples))
        samples = sample_surface(vertices, mesh.faces, mesh.colors, mesh.uv, texture)
    return detect_symmetries(samples)
