"""Optional logging of an episode to rerun (``pip install 'anyimagenav[viz]'``).

Off by default; ``anyimagenav eval --rerun`` writes one ``.rrd`` recording per
episode (open with ``rerun file.rrd``): the camera frames (RGB and depth) under
the camera's pose and pinhole, the trajectory, the goal estimate and the ground
truth in 3-D, the BEV map as an image, and the agent's state as text, on a
``step`` timeline. rerun is imported only when a logger is made.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav.types import Observation

__all__ = ["RerunLogger"]


class RerunLogger:
    """Write one episode to a rerun recording file.

    Args:
        path: Output ``.rrd`` file (its folder is created).
        application_id: rerun application id shown in the viewer.
        recording_id: Recording id (default: the file name).

    Raises:
        MissingDependencyError: rerun is not installed.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        application_id: str = "anyimagenav",
        recording_id: str | None = None,
    ) -> None:
        self.rr = require("rerun", extra="viz", purpose="rerun logging (--rerun)")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = self.rr.RecordingStream(
            application_id=application_id, recording_id=recording_id or self.path.stem
        )
        self.rec.save(str(self.path))
        self._path: list[list[float]] = []

    def _time(self, step: int) -> None:
        # rerun >= 0.23 has set_time(timeline, sequence=...); older ones set_time_sequence.
        if hasattr(self.rec, "set_time"):
            self.rec.set_time("step", sequence=int(step))
        else:
            self.rec.set_time_sequence("step", int(step))

    def log_goal(
        self, goal_rgb: NDArray[np.uint8], goal_world_from_cam: NDArray[np.float64] | None
    ) -> None:
        """Log the goal photo and, for evaluation, its ground-truth pose (step 0)."""
        rr = self.rr
        self._time(0)
        self.rec.log("goal/image", rr.Image(goal_rgb), static=True)
        if goal_world_from_cam is not None:
            p = np.asarray(goal_world_from_cam, dtype=np.float64)
            self.rec.log(
                "world/goal_gt",
                rr.Points3D([p[:3, 3]], colors=[[20, 160, 40]], radii=[0.08]),
                static=True,
            )

    def log_step(
        self,
        step: int,
        obs: Observation,
        *,
        state_text: str = "",
        bev_rgb: NDArray[np.uint8] | None = None,
        estimate_world_from_cam: NDArray[np.float64] | None = None,
    ) -> None:
        """Log one step: frames under the camera pose, trajectory, estimate, BEV, state."""
        rr = self.rr
        self._time(step)
        pose = obs.world_from_cam
        self.rec.log("world/camera", rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
        intr = obs.intrinsics
        self.rec.log(
            "world/camera/image",
            rr.Pinhole(image_from_camera=intr.K, resolution=[intr.width, intr.height]),
        )
        self.rec.log("world/camera/image/rgb", rr.Image(obs.rgb))
        self.rec.log("world/camera/image/depth", rr.DepthImage(obs.depth_m, meter=1.0))
        self._path.append([float(v) for v in pose[:3, 3]])
        if len(self._path) >= 2:
            self.rec.log("world/trajectory", rr.LineStrips3D([self._path], colors=[[40, 90, 220]]))
        if estimate_world_from_cam is not None:
            e = np.asarray(estimate_world_from_cam, dtype=np.float64)
            self.rec.log(
                "world/estimate", rr.Points3D([e[:3, 3]], colors=[[250, 140, 0]], radii=[0.08])
            )
        if bev_rgb is not None:
            self.rec.log("map/bev", rr.Image(bev_rgb))
        if state_text:
            self.rec.log("agent/state", rr.TextLog(state_text))

    def close(self) -> None:
        """Flush the recording to disk."""
        flush = getattr(self.rec, "flush", None)
        if callable(flush):
            flush()

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
