"""The training loss of a head's output as the engine picks it (``head_loss`` -> ``cov2pose.pose.LOSSES``)."""

from __future__ import annotations

import pytest

from cov2pose.models.heads import head_loss
from cov2pose.pose import LossOptions, TranslationNormalizer, training_loss

IDENTITY = TranslationNormalizer(t_min=[0.0, 0.0, 0.0], t_range=[1.0, 1.0, 1.0])  # targets already normalised


@pytest.fixture
def train_loss():
    """``train_loss(head_name, out, R_gt, t_gt, weight=1e-3)`` -> the loss dict under ``loss.kind=pose``."""

    def compute(head, out, R_gt, t_gt, weight=1e-3):
        loss = training_loss(head_loss("pose", head))
        return loss(out, {"R": R_gt, "t": t_gt}, LossOptions(normalizer=IDENTITY, weight=weight))

    return compute
