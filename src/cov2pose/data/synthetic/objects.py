"""Object meshes for the synthetic generator: a catalogue (``pybullet_data`` meshes and a procedural cup)
and user mesh files.

All meshes are returned in millimetres as :class:`cov2pose.render.RenderMesh`. The default objects are
asymmetric in shape or appearance; the untextured ones get a fixed two-tone, striped vertex colouring so
that no rotation leaves their appearance unchanged. Two more catalogue objects serve the CPU benchmark:
``bunny_plain`` (one uniform colour: a texture-less object, as most of LINEMOD's) and ``cup`` (a surface
of revolution with horizontal colour bands: symmetric under every rotation about its axis, declared as BOP's
``symmetries_continuous``). A fourth, ``printed_box`` (:mod:`~cov2pose.data.synthetic.printed_box`), is a
cuboid whose print alone breaks its shape's half-turn symmetries; none is declared for it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cov2pose.render import RenderMesh

# name -> (file inside pybullet_data, largest bounding-box side in mm, the file's up axis, two colours
# for untextured meshes). Models are turned so that +z is up, as in BOP, which makes "upper view
# hemisphere" (elevation > 0) mean what it says.
_CATALOGUE: dict[
    str, tuple[str, float, str, tuple[tuple[float, float, float], tuple[float, float, float]]]
] = {
    "duck": ("duck.obj", 100.0, "y", ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))),
    "mug": ("objects/mug.obj", 110.0, "z", ((0.85, 0.15, 0.12), (0.95, 0.85, 0.70))),
    "teddy": ("teddy2_VHACD_CHs.obj", 150.0, "y", ((0.55, 0.35, 0.18), (0.20, 0.45, 0.80))),
    "bunny": ("bunny.obj", 140.0, "z", ((0.85, 0.85, 0.80), (0.30, 0.65, 0.30))),
}
# Catalogue meshes of one uniform colour: name -> (the mesh it takes, its colour).
_PLAIN: dict[str, tuple[str, tuple[float, float, float]]] = {"bunny_plain": ("bunny", (0.67, 0.78, 0.47))}
# Rotations taking a file's up axis to +z.
_UP_TO_Z = {"z": np.eye(3), "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])}

# Object names generate_dataset uses when neither objects nor meshes are given.
DEFAULT_OBJECTS: tuple[str, ...] = ("duck", "mug", "teddy", "bunny")

# Extra catalogue meshes used as distractors (never as targets by default).
_DISTRACTORS: dict[str, tuple[str, float]] = {"lego": ("lego/lego.obj", 60.0)}


@dataclass
class ObjectModel:
    """A mesh in mm plus what the BOP ``models_info.json`` needs beyond geometry."""

    name: str
    mesh: RenderMesh
    source: str
    symmetries: dict = field(default_factory=dict)  # BOP keys symmetries_discrete / symmetries_continuous

    @property
    def center(self) -> np.ndarray:
        """Centre of the axis-aligned bounding box (mm)."""
        v = self.mesh.vertices
        return (v.min(axis=0) + v.max(axis=0)) / 2.0

    @property
    def radius(self) -> float:
        """Largest distance of a vertex from the bounding-box centre (mm)."""
        return float(np.linalg.norm(self.mesh.vertices - self.center, axis=1).max())


def available_objects() -> tuple[str, ...]:
    """Names accepted by :func:`load_object_mesh`."""
    return (*_CATALOGUE, *_PLAIN, "cup", "printed_box")


def _pybullet_data_dir() -> Path:
    try:
        import pybullet_data
    except ImportError as exc:  # pragma: no cover - pybullet is a dependency
        raise ImportError("the default objects need the 'pybullet' package (pybullet_data)") from exc
    return Path(pybullet_data.getDataPath())


def load_object_mesh(name: str) -> ObjectModel:
    """Load a default object by name (see :data:`DEFAULT_OBJECTS`), centred and scaled to mm."""
    if name == "cup":
        return cup_model()
    if name == "printed_box":
        from cov2pose.data.synthetic.printed_box import printed_box_model

        return printed_box_model()
    if name in _PLAIN:
        base, color = _PLAIN[name]
        model = load_object_mesh(base)
        model.name, model.mesh.colors = name, np.tile(np.asarray(color), (len(model.mesh.vertices), 1))
        return model
    if name not in _CATALOGUE:
        raise ValueError(f"unknown object {name!r}; available objects: {', '.join(available_objects())}")
    relative, size_mm, up, colors = _CATALOGUE[name]
    path = _pybullet_data_dir() / relative
    model = load_mesh_file(path, name=name, size_mm=size_mm, center=True)
    model.mesh.vertices = model.mesh.vertices @ _UP_TO_Z[up].T
    model.mesh.normals = model.mesh.normals @ _UP_TO_Z[up].T
    if model.mesh.texture is None:
        model.mesh.colors = two_tone_colors(model.mesh.vertices, colors[0], colors[1], seed_text=name)
    return model


def cup_model(height_mm: float = 100.0, sections: int = 64) -> ObjectModel:
    """A handle-less cup: a surface of revolution about +z (walls and an open top), with two colours in
    horizontal bands, centred on its bounding box; its symmetry about z is declared BOP's way."""
    import trimesh

    # (radius, height) profile from the bottom centre up the outside and back down the inside, mm
    profile = np.array([[0, 0], [30, 0], [32, 5], [36, 60], [40, 100], [37, 100], [33, 62], [29, 8], [0, 8]])
    mesh = trimesh.creation.revolve(profile * [1.0, height_mm / 100.0], sections=sections)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    vertices -= (vertices.min(axis=0) + vertices.max(axis=0)) / 2.0
    band = np.sin((vertices[:, 2] - vertices[:, 2].min()) / height_mm * 4.0 * np.pi) > 0
    colors = np.where(band[:, None], [0.78, 0.24, 0.16], [0.94, 0.86, 0.71])
    normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
    render_mesh = RenderMesh(vertices, np.asarray(mesh.faces, dtype=np.int64), normals, colors=colors)
    symmetry = {"symmetries_continuous": [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]}
    return ObjectModel(name="cup", mesh=render_mesh, source="trimesh.creation.revolve", symmetries=symmetry)


def load_distractor_mesh(name: str) -> ObjectModel:
    relative, size_mm = _DISTRACTORS[name]
    return load_mesh_file(_pybullet_data_dir() / relative, name=name, size_mm=size_mm, center=True)


def two_tone_colors(vertices: np.ndarray, color_a, color_b, seed_text: str) -> np.ndarray:
    """(V, 3) vertex colours in [0, 1]: two colours split by a soft oblique plane, with stripes.

    The split plane and stripe direction come from a hash of ``seed_text``, so an object always gets the
    same colouring, and both are oblique to the mesh axes, so no rotation symmetry of the shape survives.
    """
    digest = hashlib.sha256(seed_text.encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    v = np.asarray(vertices, dtype=np.float64)
    centred = v - (v.min(axis=0) + v.max(axis=0)) / 2.0
    scale = float(np.abs(centred).max()) or 1.0
    split_dir, stripe_dir = rng.normal(size=(2, 3))
    split_dir /= np.linalg.norm(split_dir)
    stripe_dir /= np.linalg.norm(stripe_dir)
    offset = rng.uniform(-0.2, 0.2)
    weight = 1.0 / (1.0 + np.exp(-(centred @ split_dir / scale - offset) * 12.0))
    colors = (1 - weight)[:, None] * np.asarray(color_a) + weight[:, None] * np.asarray(color_b)
    stripes = 0.8 + 0.2 * np.sign(np.sin(centred @ stripe_dir / scale * np.pi * 3.0))
    return np.clip(colors * stripes[:, None], 0.0, 1.0)


def _to_single_mesh(loaded, path: Path):
    import trimesh

    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise ValueError(f"mesh file {path} contains no geometry")
        meshes = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not meshes:
            raise ValueError(f"mesh file {path} has no faces (it holds no triangle mesh)")
        loaded = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"mesh file {path} has no faces (trimesh read a {type(loaded).__name__})")
    return loaded


def _texture_of(visual) -> np.ndarray | None:
    material = getattr(visual, "material", None)
    image = getattr(material, "image", None)
    if image is None:
        image = getattr(material, "baseColorTexture", None)
    if image is None:
        return None
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def load_mesh_file(
    path, name: str | None = None, size_mm: float | None = None, center: bool = False, units: str = "auto"
) -> ObjectModel:
    """Read a mesh (OBJ/PLY/GLB/STL... through trimesh; textures next to the file) into mm.

    Units: with ``size_mm`` the mesh is scaled so that its largest bounding-box side is ``size_mm``;
    otherwise ``units`` is "mm", "m" (times 1000) or "auto": a mesh whose largest side is below 5 is
    taken to be in metres, anything else in millimetres. ``center`` moves the bounding-box centre to the
    origin; a user mesh keeps its own frame by default, as BOP models do.

    Raises FileNotFoundError for a missing file and ValueError, naming the file, for one trimesh cannot
    read, one without faces, non-finite coordinates, or zero size.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:
        raise ValueError(f"could not read mesh file {path}: {exc}") from exc
    mesh = _to_single_mesh(loaded, path)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0 or len(vertices) == 0:
        raise ValueError(f"mesh file {path} has no faces")
    if not np.all(np.isfinite(vertices)):
        raise ValueError(f"mesh file {path} has non-finite vertex coordinates")
    extent = float(np.ptp(vertices, axis=0).max())
    areas = mesh.area_faces if len(faces) else np.zeros(0)
    if extent <= 1e-9 or not np.any(areas > 0):
        raise ValueError(f"mesh file {path} has zero size (its vertices span {extent})")

    if size_mm is not None:
        scale = size_mm / extent
    elif units == "mm":
        scale = 1.0
    elif units == "m":
        scale = 1000.0
    elif units == "auto":
        scale = 1000.0 if extent < 5.0 else 1.0
    else:
        raise ValueError(f"units must be 'auto', 'mm' or 'm', got {units!r}")
    shift = (vertices.min(axis=0) + vertices.max(axis=0)) / 2.0 if center else np.zeros(3)
    vertices_mm = (vertices - shift) * scale

    visual = mesh.visual
    uv = texture = colors = None
    if visual.kind == "texture" and getattr(visual, "uv", None) is not None:
        texture = _texture_of(visual)
        if texture is not None:
            uv = np.asarray(visual.uv, dtype=np.float64)
    if texture is None and visual.kind in ("vertex", "face"):
        colors = np.asarray(visual.vertex_colors, dtype=np.float64)[:, :3] / 255.0
    normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
    normals = np.where(np.isfinite(normals), normals, 0.0)
    render_mesh = RenderMesh(vertices_mm, faces, normals, uv=uv, texture=texture, colors=colors)
    return ObjectModel(name=name or path.stem, mesh=render_mesh, source=str(path))


def primitive_meshes() -> list[ObjectModel]:
    """Simple distractor shapes (box, cylinder, capsule, sphere, cone), about 1 mm across."""
    import trimesh

    shapes = {
        "box": trimesh.creation.box(extents=(1.0, 0.6, 0.4)),
        "cylinder": trimesh.creation.cylinder(radius=0.3, height=1.0, sections=24),
        "capsule": trimesh.creation.capsule(radius=0.25, height=0.6, count=(12, 12)),
        "sphere": trimesh.creation.icosphere(subdivisions=2, radius=0.5),
        "cone": trimesh.creation.cone(radius=0.4, height=0.9, sections=24),
    }
    models = []
    for name, mesh in shapes.items():
        render_mesh = RenderMesh(
            np.asarray(mesh.vertices, dtype=np.float64),
            np.asarray(mesh.faces, dtype=np.int64),
            np.asarray(mesh.vertex_normals, dtype=np.float64),
        )
        models.append(ObjectModel(name=name, mesh=render_mesh, source=f"trimesh.creation.{name}"))
    return models


def mesh_diameter(vertices) -> float:
    """Largest distance between two vertices, computed over the convex hull's vertices (mm)."""
    from scipy.spatial import ConvexHull
    from scipy.spatial.distance import cdist

    v = np.asarray(vertices, dtype=np.float64)
    try:
        hull_points = v[ConvexHull(v).vertices]
    except Exception:  # flat or degenerate point sets: fall back to all vertices
        hull_points = np.unique(v, axis=0)
    best = 0.0
    for start in range(0, len(hull_points), 2048):  # chunks keep memory bounded for large hulls
        best = max(best, float(cdist(hull_points[start : start + 2048], hull_points).max()))
    return best


def models_info_entry(model: ObjectModel) -> dict:
    """The ``models_info.json`` entry of a model: diameter, min_x/y/z, size_x/y/z, symmetries if known."""
    v = model.mesh.vertices
    lo, hi = v.min(axis=0), v.max(axis=0)
    info = {
        "diameter": mesh_diameter(v),
        "min_x": float(lo[0]),
        "min_y": float(lo[1]),
        "min_z": float(lo[2]),
        "size_x": float(hi[0] - lo[0]),
        "size_y": float(hi[1] - lo[1]),
        "size_z": float(hi[2] - lo[2]),
    }
    info.update(model.symmetries)
    return info
