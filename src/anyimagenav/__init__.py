"""anyimagenav: precise, last-meter image-goal navigation.

Import components from their subpackages (``anyimagenav.geometry``,
``anyimagenav.mapping``, ``anyimagenav.planning``, ...). Importing the top-level
package loads no heavy dependency (torch, open3d, cv2, skfmm).
"""

import logging

from anyimagenav.errors import (
    AnyImageNavError,
    BackendError,
    ConfigError,
    ConventionError,
    DegenerateInputError,
    MapBoundsError,
    MissingDependencyError,
    ShapeError,
)
from anyimagenav.types import CameraIntrinsics, Observation

__version__ = "0.1.0.dev0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "AnyImageNavError",
    "BackendError",
    "CameraIntrinsics",
    "ConfigError",
    "ConventionError",
    "DegenerateInputError",
    "MapBoundsError",
    "MissingDependencyError",
    "Observation",
    "ShapeError",
    "__version__",
]
