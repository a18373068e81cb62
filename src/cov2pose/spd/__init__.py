"""cov2pose.spd: deep learning on the manifold of symmetric positive definite matrices.

Covariance pooling, matrix functions with exact (Daleckii-Krein) gradients, BiMap / ReEig / LogEig layers,
the Stiefel manifold and a mixed Riemannian + Adam optimizer. Needs nothing from the pose code.
"""

from cov2pose.spd.covariance import channel_covariance, spatial_covariance, token_covariance
from cov2pose.spd.eigh import EighConvergenceError, symmetric_eigh
from cov2pose.spd.functional import expeig, invsqrtm, logeig, reeig, sqrtm
from cov2pose.spd.layers import BiMap, LogEig, ReEig, SPDNet
from cov2pose.spd.optim import MixedOptimizer
from cov2pose.spd.stiefel import Stiefel, StiefelParameter

__all__ = [
    "BiMap",
    "EighConvergenceError",
    "LogEig",
    "MixedOptimizer",
    "ReEig",
    "SPDNet",
    "Stiefel",
    "StiefelParameter",
    "channel_covariance",
    "expeig",
    "invsqrtm",
    "logeig",
    "reeig",
    "spatial_covariance",
    "sqrtm",
    "symmetric_eigh",
    "token_covariance",
]
