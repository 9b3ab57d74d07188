"""Write episode frames to a video: MP4 through OpenCV, else an animated GIF.

OpenCV's wheels carry an FFmpeg build with the ``mp4v`` codec; where a build has
no codec (``VideoWriter`` does not open, or writes nothing) the frames go to an
animated GIF through Pillow, and without Pillow to numbered PNGs in a folder.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import is_available
from anyimagenav._validate import check_image
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.viz.canvas import cv2_module, save_png

__all__ = ["VideoSink"]


class VideoSink:
    """Collect RGB frames and write them as ``<stem>.mp4`` (or ``.gif`` / PNG folder).

    Every frame must have the first frame's size.

    Args:
        stem: Output path without extension, e.g. ``demo/episode``.
        fps: Frames per second.
        prefer: ``"mp4"`` (default) or ``"gif"``.
    """

    def __init__(self, stem: str | os.PathLike[str], *, fps: int = 8, prefer: str = "mp4") -> None:
        if fps < 1:
            raise ConfigError(f"fps must be >= 1, got {fps}")
        if prefer not in ("mp4", "gif"):
            raise ConfigError(f"prefer must be 'mp4' or 'gif', got {prefer!r}")
        self.stem = Path(stem)
        self.fps = int(fps)
        self.prefer = prefer
        self.size: tuple[int, int] | None = None
        self._writer: Any = None
        self._frames: list[NDArray[np.uint8]] = []  # kept only when not writing MP4
        self.path: Path | None = None
        self.n_frames = 0

    def add(self, frame: NDArray[np.uint8]) -> None:
        """Append one ``(H, W, 3)`` uint8 RGB frame."""
        img = check_image("frame", frame, channels=3, dtype=np.uint8)
        h, w = img.shape[:2]
        if self.size is None:
            self.size = (w, h)
            self.stem.parent.mkdir(parents=True, exist_ok=True)
            if self.prefer == "mp4":
                self._open_mp4()
        elif self.size != (w, h):
            raise ShapeError(
                "frame", f"size {self.size[0]}x{self.size[1]} (the first frame's)", f"{w}x{h}"
            )
        if self._writer is not None:
            cv2 = cv2_module()
            self._writer.write(cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR))
        else:
            self._frames.append(np.array(img, copy=True))
        self.n_frames += 1

    def _open_mp4(self) -> None:
        cv2 = cv2_module()
        assert self.size is not None  # set by add() before this call
        path = self.stem.with_suffix(".mp4")
        writer = cv2.VideoWriter(
            str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(self.fps), self.size
        )
        if writer.isOpened():
            self._writer, self.path = writer, path
        else:
            writer.release()

    def close(self) -> Path | None:
        """Finish the file and return its path (None when no frame was added)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
            assert self.path is not None
            if self.path.is_file() and self.path.stat().st_size > 0:
                return self.path
            # No codec after all: nothing usable was written, and the frames are gone.
            self.path.unlink(missing_ok=True)
            self.path = None
            return None
        if not self._frames:
            return self.path
        if is_available("PIL"):
            from PIL import Image

            path = self.stem.with_suffix(".gif")
            images = [Image.fromarray(f) for f in self._frames]
            images[0].save(
                path, save_all=True, append_images=images[1:], duration=int(1000 / self.fps), loop=0
            )
        else:
            path = self.stem.with_name(self.stem.name + "_frames")
            for i, f in enumerate(self._frames):
                save_png(path / f"{i:05d}.png", f)
        self._frames = []
        self.path = path
        return path
