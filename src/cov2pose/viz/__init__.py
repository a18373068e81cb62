"""cov2pose.viz: 3D bounding boxes on images (prediction blue, ground truth green) and plots."""

from .boxes import (
    BLUE,
    BOX_EDGES,
    GREEN,
    box_corners,
    box_corners_from_models_info,
    box_corners_from_points,
    draw_box,
    draw_pose_boxes,
    save_pose_visualisation,
)
from .curves import (
    plot_accuracy_curves,
    plot_training_curves,
    plot_validation_by_epoch,
    read_metrics_csv,
    read_resumed_metrics_csvs,
    validation_by_epoch,
)

__all__ = [
    "BLUE",
    "BOX_EDGES",
    "GREEN",
    "box_corners",
    "box_corners_from_models_info",
    "box_corners_from_points",
    "draw_box",
    "draw_pose_boxes",
    "plot_accuracy_curves",
    "plot_training_curves",
    "plot_validation_by_epoch",
    "read_metrics_csv",
    "read_resumed_metrics_csvs",
    "save_pose_visualisation",
    "validation_by_epoch",
]
