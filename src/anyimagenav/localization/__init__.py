"""Last-meter localization: keyframe memory, geometric verification (Eq. 7-8),
the Sim(3)-aligned goal-pose localizer (Eq. 9) and confidence-monitored refinement (Eq. 10).

Pure numpy; backends are passed in as instances.
"""

from anyimagenav.localization.denoise import DenoiseOutcome, FrameDenoiser, FrameDenoiserConfig
from anyimagenav.localization.keyframes import (
    KeyframeMemory,
    KeyframeMemoryConfig,
    KeyframeWindow,
    LongWindow,
    position_spread,
)
from anyimagenav.localization.localizer import (
    LastMeterLocalizer,
    LastMeterLocalizerConfig,
    LocalizationQuality,
    LocalizationResult,
    depth_scale,
)
from anyimagenav.localization.refiner import PoseRefiner, PoseRefinerConfig
from anyimagenav.localization.verifier import (
    GeometryVerifier,
    GeometryVerifierConfig,
    VerificationResult,
    minmax_normalise,
    s_conf_from_scores,
    views_from_observations,
)

__all__ = [
    "DenoiseOutcome",
    "FrameDenoiser",
    "FrameDenoiserConfig",
    "GeometryVerifier",
    "GeometryVerifierConfig",
    "KeyframeMemory",
    "KeyframeMemoryConfig",
    "KeyframeWindow",
    "LastMeterLocalizer",
    "LastMeterLocalizerConfig",
    "LocalizationQuality",
    "LocalizationResult",
    "LongWindow",
    "PoseRefiner",
    "PoseRefinerConfig",
    "VerificationResult",
    "depth_scale",
    "minmax_normalise",
    "position_spread",
    "s_conf_from_scores",
    "views_from_observations",
]
