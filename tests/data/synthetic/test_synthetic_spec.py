from __future__ import annotations

import argparse

import numpy as np
import pytest

from cov2pose.cli.synth import add_arguments
from cov2pose.data.synthetic.layout import SceneConfig
from cov2pose.data.synthetic.spec import SynthSpec
from cov2pose.render import default_intrinsics


def test_the_synth_command_has_the_specs_defaults():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["out"])
    spec = SynthSpec()
    for name in ("n_train", "n_test", "seed", "width", "height", "occluders"):
        assert getattr(args, name) == getattr(spec, name), name
    assert args.objects is spec.objects is None


def test_occluders_is_the_scenes_setting_given_either_way():
    assert SynthSpec().occluders == SceneConfig().occluders == 2
    assert SynthSpec(occluders=0).scene.occluders == 0
    assert SynthSpec(scene={"occluders": 3}).occluders == 3
    assert SynthSpec(occluders=1, scene=SceneConfig(occluders=3)).scene.occluders == 1


def test_the_default_camera_follows_the_image_size():
    spec = SynthSpec(width=320, height=240)
    np.testing.assert_allclose(spec.intrinsics(), default_intrinsics(320, 240))
    assert spec.K is None and spec.intrinsics()[0, 0] == pytest.approx(572.4114 / 2)
    K = [[100.0, 0.0, 50.0], [0.0, 100.0, 40.0], [0.0, 0.0, 1.0]]
    np.testing.assert_array_equal(SynthSpec(width=100, height=80, K=np.array(K)).intrinsics(), K)


def test_a_scene_range_is_two_ordered_finite_numbers():
    assert SceneConfig(inplane=[-15, 15]).inplane == (-15.0, 15.0)
    for bad in ([1.0], [2.0, 1.0], [0.0, float("nan")], ["a", "b"]):
        with pytest.raises(ValueError, match=r"^synth\.scene\.inplane=.*: expected a \(low, high\) range"):
            SceneConfig(inplane=bad)
    with pytest.raises(ValueError, match=r"^synth\.scene\.elevation=.*: expected a range within \[-90, 90\]"):
        SceneConfig(elevation=(0.0, 100.0))
