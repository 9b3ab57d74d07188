"""Sensor-noise level of an image: Immerkaer's fast estimator of additive white noise.

Used wherever the library adapts to the camera's noise (the weight-free backend's
smoothing before SIFT, the keyframes' multi-frame denoising) so that every component
measures noise the same way.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["estimate_noise_grey"]

_LAPLACE_DIFF = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def estimate_noise_grey(cv2: Any, grey: NDArray[np.uint8]) -> float:
    """Std of additive white noise in a grey image, grey levels (Immerkaer 1996).

    The mean absolute response to the difference of two Laplacians, times
    sqrt(pi / 2) / 6, over the interior pixels. Texture adds to it (clean
    renders give 1.5-4), so compare it with a threshold well above that.

    Args:
        cv2: The OpenCV module (passed in so that this module imports nothing heavy).
        grey: (H, W) uint8 grey image.

    Returns:
        The estimate in grey levels; 0 for images smaller than 3 x 3.
    """
    if grey.shape[0] < 3 or grey.shape[1] < 3:
        return 0.0
    r = cv2.filter2D(grey.astype(np.float32), -1, _LAPLACE_DIFF)[1:-1, 1:-1]
    return float(math.sqrt(math.pi / 2.0) * np.abs(r).mean() / 6.0)
