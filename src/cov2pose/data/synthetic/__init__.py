"""cov2pose.data.synthetic: a synthetic BOP dataset generator rendered on the CPU (``cov2pose synth``).

    >>> from cov2pose.data.synthetic import generate_dataset, DEFAULT_OBJECTS   # doctest: +SKIP
    >>> generate_dataset("synth", objects=["duck"], n_train=200, n_test=50, width=320, height=240)  # +SKIP
    >>> generate_dataset("synth", SynthSpec(objects=["duck"], n_train=200), workers=2)  # doctest: +SKIP

Names are imported lazily so that ``cov2pose --help`` does not pay for trimesh / OpenGL imports.
"""

from __future__ import annotations

from cov2pose._lazy import lazy_exports

_EXPORTS = {
    "generate_dataset": "cov2pose.data.synthetic.generator",
    "resolve_objects": "cov2pose.data.synthetic.generator",
    "SceneConfig": "cov2pose.data.synthetic.layout",
    "SynthSpec": "cov2pose.data.synthetic.spec",
    "DEFAULT_OBJECTS": "cov2pose.data.synthetic.objects",
    "ObjectModel": "cov2pose.data.synthetic.objects",
    "available_objects": "cov2pose.data.synthetic.objects",
    "load_object_mesh": "cov2pose.data.synthetic.objects",
    "load_mesh_file": "cov2pose.data.synthetic.objects",
    "mesh_diameter": "cov2pose.data.synthetic.objects",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
