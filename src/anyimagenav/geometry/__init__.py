"""Geometry core: SE(3)/Sim(3) maths, camera projection, frame converters, Sim(3) alignment.

Pure numpy; see ``docs/conventions.md`` for frames and units.
"""

from anyimagenav.geometry.camera import (
    pixel_rays,
    project_points,
    unproject_depth,
    unproject_pixels,
)
from anyimagenav.geometry.frames import (
    OPENCV_FROM_OPENGL,
    OURS_FROM_HABITAT,
    habitat_pose_to_ours,
    habitat_to_ours_points,
    matrix_from_quat_wxyz,
    matrix_from_quat_xyzw,
    opencv_from_opengl_pose,
    opengl_from_opencv_pose,
    ours_pose_to_habitat,
    ours_to_habitat_points,
    quat_wxyz_from_matrix,
    quat_xyzw_from_matrix,
)
from anyimagenav.geometry.sim3 import (
    Sim3,
    Sim3Aligner,
    Sim3AlignerConfig,
    Sim3Alignment,
    position_conditioning,
    umeyama,
)
from anyimagenav.geometry.transforms import (
    camera_yaw_pitch,
    compose,
    invert_se3,
    look_at,
    make_pose,
    rot_x,
    rot_y,
    rot_z,
    transform_points,
    wrap_angle,
    yaw_of,
)
from anyimagenav.geometry.view_agreement import (
    LocalAgreement,
    ViewAgreement,
    best_view_agreement,
    view_agreement,
)

__all__ = [
    "OPENCV_FROM_OPENGL",
    "OURS_FROM_HABITAT",
    "LocalAgreement",
    "Sim3",
    "Sim3Aligner",
    "Sim3AlignerConfig",
    "Sim3Alignment",
    "ViewAgreement",
    "best_view_agreement",
    "camera_yaw_pitch",
    "compose",
    "habitat_pose_to_ours",
    "habitat_to_ours_points",
    "invert_se3",
    "look_at",
    "make_pose",
    "matrix_from_quat_wxyz",
    "matrix_from_quat_xyzw",
    "opencv_from_opengl_pose",
    "opengl_from_opencv_pose",
    "ours_pose_to_habitat",
    "ours_to_habitat_points",
    "pixel_rays",
    "position_conditioning",
    "project_points",
    "quat_wxyz_from_matrix",
    "quat_xyzw_from_matrix",
    "rot_x",
    "rot_y",
    "rot_z",
    "transform_points",
    "umeyama",
    "unproject_depth",
    "unproject_pixels",
    "view_agreement",
    "wrap_angle",
    "yaw_of",
]
