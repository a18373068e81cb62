"""cov2pose.data.synthetic: a synthetic BOP dataset generator rendered on the CPU (``cov2pose synth``).

    >>> from cov2pose.data.synthetic import generate_dataset, DEFAULT_OBJECTS   # doctest: +SKIP
    >>> generate_dataset("synth", objects=["duck"], n_train=200, n_test=50, width=320)  # doctest: +SKIP
    >>> generate_dataset("synth", SynthSpec(objects=["duck"], n_train=200), workers=2)  # doctest: +SKIP

Names are imported lazily so that ``cov2pose --help`` does not pay for trimesh / OpenGL imports.
"""

from __future__ import annotations

from cov2pose._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        ".generator": ("generate_dataset", "resolve_objects"),
        ".layout": ("SceneConfig",),
        ".spec": ("SynthSpec",),
        ".objects": (
            "DEFAULT_OBJECTS",
            "ObjectModel",
            "available_objects",
            "load_object_mesh",
            "load_mesh_file",
            "mesh_diameter",
        ),
    },
)
