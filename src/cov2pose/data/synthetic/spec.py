"""What a synthetic dataset holds: objects, image counts and size, camera, scene settings, file formats."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cov2pose.data.synthetic.layout import SceneConfig
from cov2pose.render import default_intrinsics, validate_intrinsics

RGB_FORMATS = ("png", "jpg")


def check_count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True, eq=False)
class SynthSpec:
    """Everything that decides the files of a synthetic dataset (the number of workers does not).

    objects: default object names (see DEFAULT_OBJECTS; None = all of them unless meshes are given);
    meshes: extra mesh files (OBJ/PLY/GLB..., units per ``mesh_units``, see ``load_mesh_file``); obj ids run
    from 1 over objects then meshes. n_train / n_test: images in ``train_pbr/`` and ``test/``, split into
    scenes of ``images_per_scene``. K: (3, 3) intrinsics, default a LINEMOD-like camera scaled to the image.
    scene: a SceneConfig (or a dict of its fields) for poses, sizes, light and noise; occluders: distractors
    per image (default: ``scene.occluders``). rgb_format: "png" or "jpg". preview: also write
    ``preview.png``, the first training images with their visible outlines and the models' 3D boxes drawn
    from the written ground truth. symmetries: {object name: statement} ("none", "continuous:z",
    "discrete:z:2", ...; see ``symmetry.stated_symmetries``) written to ``models_info.json``; the objects
    not named keep the catalogue's declared symmetries or, for meshes, the detected ones.
    """

    objects: Sequence[str] | str | None = None
    meshes: Sequence[str | os.PathLike] | str | os.PathLike = ()
    n_train: int = 200
    n_test: int = 50
    seed: int = 0
    width: int = 640
    height: int = 480
    occluders: int | None = None
    K: Any = None  # array-like (3, 3); stored as a float64 array
    scene: SceneConfig | dict | None = None  # stored as a SceneConfig
    images_per_scene: int = 100
    rgb_format: str = "png"
    write_depth: bool = True
    mesh_units: str = "auto"
    preview: bool = True
    symmetries: Mapping[str, str] | None = None  # object name -> statement; others: declared or detected

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # a frozen dataclass stores its checked values this way
        n_train, n_test = check_count("n_train", self.n_train, 0), check_count("n_test", self.n_test, 0)
        if n_train + n_test == 0:
            raise ValueError("n_train + n_test must be at least 1")
        set_(self, "n_train", n_train)
        set_(self, "n_test", n_test)
        set_(self, "images_per_scene", check_count("images_per_scene", self.images_per_scene, 1))
        set_(self, "seed", check_count("seed", self.seed, 0))
        if self.rgb_format not in RGB_FORMATS:
            raise ValueError(f"rgb_format must be 'png' or 'jpg', got {self.rgb_format!r}")
        K = default_intrinsics(self.width, self.height) if self.K is None else self.K
        set_(self, "K", validate_intrinsics(K, self.width, self.height))
        scene = _scene_config(self.scene)
        if self.occluders is not None:
            scene = dataclasses.replace(scene, occluders=self.occluders)
        set_(self, "scene", scene)
        set_(self, "occluders", scene.occluders)
        objects, meshes = self.objects, self.meshes
        set_(self, "objects", [objects] if isinstance(objects, str) else objects)
        set_(self, "meshes", [meshes] if isinstance(meshes, (str, os.PathLike)) else list(meshes))


def _scene_config(scene) -> SceneConfig:
    if isinstance(scene, SceneConfig):
        return scene
    if not scene:
        return SceneConfig()
    known = {f.name for f in dataclasses.fields(SceneConfig)}
    if set(scene) - known:
        raise ValueError(f"unknown scene settings {sorted(set(scene) - known)}; known: {sorted(known)}")
    return SceneConfig(**scene)
