from __future__ import annotations

from pathlib import Path

import pytest
from synth_helpers import SMALL


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory) -> Path:
    """The default scene (all default objects, distractors) at 160x120: 2 train scenes, 1 test scene."""
    from cov2pose.data.synthetic import generate_dataset

    return generate_dataset(tmp_path_factory.mktemp("synth") / "ds", **SMALL)
