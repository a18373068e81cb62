"""What a synthetic dataset holds: objects, image counts and size, camera, scene settings, file formats.

One schema for ``cov2pose synth``, :func:`generate_dataset` and the ``synth`` section of an experiment
config: :class:`SynthSettings` (everything but the seed; the config's ``synth`` section adds the number of
workers and takes the seed from the config's ``seed``) and :class:`SynthSpec` (the settings and the seed).
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BeforeValidator, Field, Strict, model_validator

from cov2pose._typed_config import Expect, Name, Names, Section
from cov2pose.data.synthetic.layout import SceneConfig
from cov2pose.render import default_intrinsics, validate_intrinsics

Count = Annotated[int, Field(ge=0)]
Size = Annotated[int, Field(ge=1)]
Row = Annotated[tuple[float, float, float], Strict(False)]
Matrix = Annotated[
    tuple[Row, Row, Row],
    Strict(False),
    BeforeValidator(lambda K: np.asarray(K, dtype=float).tolist() if isinstance(K, np.ndarray) else K),
    Expect("a 3x3 intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]"),
]


def check_count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


class SynthSettings(Section):
    """Everything that decides the files of a synthetic dataset but the seed (the number of workers does
    not decide them)."""

    prefix: ClassVar[str] = "synth"

    objects: Names | None = None
    """Catalogue object names (see DEFAULT_OBJECTS); null: all of them unless meshes are given."""
    meshes: Annotated[Names, Expect("a list of mesh files")] = ()
    """Mesh files of your own objects (OBJ/PLY/GLB..., units per mesh_units, see load_mesh_file); obj ids
    run from 1 over the objects, then the meshes."""
    symmetries: Annotated[
        dict[Name, Name],
        BeforeValidator(lambda v: {} if v is None else v),
        Expect("a mapping of object name -> statement"),
    ] = {}
    """{object name: statement} ("none", "continuous:z", "discrete:z:2", ...; see
    symmetry.stated_symmetries) written to models_info.json; the objects not named keep the catalogue's
    declared symmetries or, for meshes, the detected ones."""
    n_train: Count = 200
    """Images in train_pbr/."""
    n_test: Count = 50
    """Images in test/."""
    width: Size = 640
    height: Size = 480
    occluders: Count | None = None
    """Distractors per image; null: scene.occluders (given, it sets scene.occluders)."""
    K: Matrix | None = None
    """The (3, 3) intrinsics; null: a LINEMOD-like camera scaled to the image."""
    scene: SceneConfig = SceneConfig()
    """Poses, sizes, light and noise."""
    images_per_scene: Size = 100
    """The splits are cut into scenes of this many images."""
    rgb_format: Literal["png", "jpg"] = "png"
    write_depth: bool = True
    mesh_units: Literal["auto", "mm", "m"] = "auto"
    """Units of the mesh files; "auto": mm, or m if a mesh is smaller than 5 units."""
    preview: bool = True
    """Also write preview.png: the first training images with their visible outlines and the models' 3D
    boxes drawn from the written ground truth."""

    @model_validator(mode="before")
    @classmethod
    def _occluders_in_the_scene(cls, data: Any) -> Any:
        """``occluders`` is the scene's number of occluders, given either way."""
        if not isinstance(data, dict):
            return data
        scene = data.get("scene")
        if isinstance(scene, SceneConfig):
            scene = scene.to_dict()
        elif not isinstance(scene, (dict, type(None))):
            return data  # refused by the field's check
        scene = dict(scene or {})
        if data.get("occluders") is not None:
            scene["occluders"] = data["occluders"]
        return {**data, "scene": scene, "occluders": scene.get("occluders", SceneConfig().occluders)}

    @model_validator(mode="after")
    def _some_images_and_a_camera(self) -> SynthSettings:
        if self.n_train + self.n_test == 0:
            raise ValueError("synth: n_train + n_test must be at least 1")
        self.intrinsics()  # a bad K or image size is refused here
        return self

    def intrinsics(self) -> np.ndarray:
        """K as a float64 (3, 3) array (the default camera when ``K`` is null)."""
        if self.K is None:
            return default_intrinsics(self.width, self.height)
        return validate_intrinsics(self.K, self.width, self.height)


class SynthSpec(SynthSettings):
    """A synthetic dataset: its settings and the seed; the same spec, the same files."""

    seed: Count = 0
