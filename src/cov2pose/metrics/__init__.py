"""cov2pose.metrics: pose-estimation metrics (numpy in, floats out).

add, adi, add_batch, adi_batch              ADD / ADI (ADD-S) errors, unit of the points (BOP: mm)
add_s_error, add_s_correct(_batch)          ADD(-S): ADI for symmetric objects, correct below 10% diameter
vocap_auc                                   PoseCNN's AUC up to 10 cm, percent, distances in metres
rotation_error_deg, translation_error       geodesic angle (deg), Euclidean distance (input unit)
camera_pose_errors, speedplus_score         Cambridge Landmarks (PoseNet) and SPEED+ scores
object_scores, per_object_table, render_markdown    the paper's per-object tables
cov2pose.metrics.bop_ar                     the BOP Challenge's AR: MSSD, MSPD, VSD, matching, recall
"""

from __future__ import annotations

from cov2pose.metrics.auc import vocap_auc
from cov2pose.metrics.camera import camera_pose_errors, speedplus_score
from cov2pose.metrics.pose_errors import (
    accuracy_percent,
    add,
    add_batch,
    add_s_correct,
    add_s_correct_batch,
    add_s_error,
    add_s_error_batch,
    adi,
    adi_batch,
    is_pose_correct,
)
from cov2pose.metrics.rotations import (
    matrix_to_quaternion,
    quaternion_angle_deg,
    quaternion_to_matrix,
    rotation_error_deg,
    translation_error,
)
from cov2pose.metrics.tables import (
    ADD_S,
    AUC_ADD_S,
    AUC_ADDS,
    PAPER_TABLE_METRICS,
    object_scores,
    per_object_table,
    render_markdown,
)

__all__ = [
    "ADD_S",
    "AUC_ADDS",
    "AUC_ADD_S",
    "PAPER_TABLE_METRICS",
    "accuracy_percent",
    "add",
    "add_batch",
    "add_s_correct",
    "add_s_correct_batch",
    "add_s_error",
    "add_s_error_batch",
    "adi",
    "adi_batch",
    "camera_pose_errors",
    "is_pose_correct",
    "matrix_to_quaternion",
    "object_scores",
    "per_object_table",
    "quaternion_angle_deg",
    "quaternion_to_matrix",
    "render_markdown",
    "rotation_error_deg",
    "speedplus_score",
    "translation_error",
    "vocap_auc",
]
