"""cov2pose.pose: rotation representations, the Cholesky pose codec (eq. 9), the Euler SPD(3) variant,
the pose loss (eq. 10), ablation and symmetry-pilot losses in one registry (``LOSSES``), and translation
normalisation.

Conventions: rotations act on column vectors (x' = R x + t); the 6D representation is the first two
columns of R; quaternions are scalar-first (w, x, y, z); all functions take arbitrary batch dims.
"""

from .cholesky_codec import (
    cholesky_factor_to_pose,
    decode_pose,
    encode_pose,
    factor_to_pose_unchecked,
    pose_to_cholesky_factor,
)
from .euler_codec import (
    decode_pose_euler,
    encode_pose_euler,
    euler_pose_to_cholesky_factor,
    euler_to_rotation,
    rotation_to_euler,
    wrap_angles,
)
from .losses import (
    LOSSES,
    LossOptions,
    log_tangent_loss,
    orthonormality_regularizer,
    point_pose_loss,
    pose_loss,
    training_loss,
    translation_error,
)
from .normalize import TranslationNormalizer
from .rotation import (
    geodesic_distance,
    quaternion_to_rotation,
    random_rotation,
    rotation_from_6d,
    rotation_from_axis_angle,
    rotation_to_6d,
    rotation_to_axis_angle,
    rotation_to_quaternion,
    skew,
    valid_6d,
)
from .symmetry import (
    add_distances,
    symmetric_geodesic_distance,
    symmetry_tensors,
    transform_points,
)

__all__ = [
    "LOSSES",
    "LossOptions",
    "TranslationNormalizer",
    "add_distances",
    "cholesky_factor_to_pose",
    "factor_to_pose_unchecked",
    "decode_pose",
    "decode_pose_euler",
    "encode_pose",
    "encode_pose_euler",
    "euler_pose_to_cholesky_factor",
    "euler_to_rotation",
    "geodesic_distance",
    "log_tangent_loss",
    "orthonormality_regularizer",
    "point_pose_loss",
    "pose_loss",
    "pose_to_cholesky_factor",
    "quaternion_to_rotation",
    "random_rotation",
    "rotation_from_6d",
    "rotation_from_axis_angle",
    "rotation_to_6d",
    "rotation_to_axis_angle",
    "rotation_to_euler",
    "rotation_to_quaternion",
    "skew",
    "symmetric_geodesic_distance",
    "symmetry_tensors",
    "training_loss",
    "transform_points",
    "translation_error",
    "valid_6d",
    "wrap_angles",
]
