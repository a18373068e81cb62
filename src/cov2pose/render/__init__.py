"""cov2pose.render: a headless CPU renderer (moderngl on EGL / llvmpipe) with the OpenCV / BOP camera.

moderngl itself is imported only when a Renderer is created.
"""

from cov2pose.render.camera import (
    default_intrinsics,
    opencv_to_gl_projection,
    project_points,
    validate_intrinsics,
)
from cov2pose.render.renderer import Instance, Light, Renderer, RenderMesh, RenderResult, create_context

__all__ = [
    "Instance",
    "Light",
    "RenderMesh",
    "RenderResult",
    "Renderer",
    "create_context",
    "default_intrinsics",
    "opencv_to_gl_projection",
    "project_points",
    "validate_intrinsics",
]
