"""Pictures: CDF plot, BEV rendering (orientation, overlays), video sink, rerun logger
(with a stand-in rerun module: the real one is an optional extra)."""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from anyimagenav.errors import ConfigError, MissingDependencyError, ShapeError
from anyimagenav.eval.report import error_distributions
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.mapping.topdown import PALETTE as TOPDOWN
from anyimagenav.types import CameraIntrinsics, Observation
from anyimagenav.viz.bev import BevLayers, render_bev
from anyimagenav.viz.canvas import save_png
from anyimagenav.viz.plots import PALETTE, cdf_plot, error_cdf_image
from anyimagenav.viz.video import VideoSink


def test_cdf_plot_draws_each_series() -> None:
    img = cdf_plot({"a": [0.1, 0.2, 0.3], "b": [], "c": [float("nan"), 1.0]},
                   title="t", xlabel="m", x_max=1.0, size=(320, 240))  # fmt: skip
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    for color in PALETTE[:1]:
        assert (img == np.array(color, dtype=np.uint8)).all(axis=2).sum() > 20
    with pytest.raises(ConfigError, match="at least"):
        cdf_plot({}, title="t", xlabel="m", size=(50, 50))
    with pytest.raises(ConfigError, match="x_max"):
        cdf_plot({"a": [1.0]}, title="t", xlabel="m", x_max=-1.0)


def _rec(eid: str, diff: str, pos: float | None, head: float, ok: bool = True) -> dict[str, Any]:
    metrics = {"eps_pos_m": pos, "eps_head_deg": head}
    return {"episode_id": eid, "difficulty": diff, "status": "ok" if ok else "error",
            "metrics": metrics if ok else {}}  # fmt: skip


def test_the_report_returns_error_data_and_viz_draws_it() -> None:
    recs = [
        _rec("a", "hard", 0.5, 3.0),
        _rec("b", "easy", 0.1, 1.0),
        _rec("c", "easy", None, 2.0),  # no position error recorded: left out of that panel
        _rec("d", "medium", 9.0, 9.0, ok=False),  # an error episode: left out
    ]
    one = error_distributions({"run": recs})
    assert one == {
        "eps_pos_m": {"all": [0.5, 0.1], "easy": [0.1], "medium": [], "hard": [0.5]},
        "eps_head_deg": {"all": [3.0, 1.0, 2.0], "easy": [1.0, 2.0], "medium": [], "hard": [3.0]},
    }
    two = error_distributions({"r1": recs[:1], "r2": recs[1:2]})
    assert two == {"eps_pos_m": {"r1": [0.5], "r2": [0.1]},
                   "eps_head_deg": {"r1": [3.0], "r2": [1.0]}}  # fmt: skip
    img = error_cdf_image(one)
    assert img.shape == (360, 960, 3) and img.dtype == np.uint8
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 10  # axes, text and lines drawn
    with pytest.raises(ConfigError, match="eps_head_deg"):
        error_cdf_image({"eps_pos_m": one["eps_pos_m"]})


def test_bev_north_is_up_and_east_is_right() -> None:
    spec = GridSpec((0.0, 0.0), 0.1, (100, 100))  # 10 m x 10 m
    obstacles = np.zeros((100, 100), dtype=bool)
    obstacles[90:95, 5:10] = True  # the north-west corner (large y, small x)
    explored = np.ones((100, 100), dtype=bool)
    img = render_bev(BevLayers(spec, explored, obstacles), size_px=100, crop=False)
    dark = (img == np.array(TOPDOWN["obstacle"], dtype=np.uint8)).all(axis=2)
    rows, cols = np.nonzero(dark)
    assert rows.max() < 15 and cols.max() < 15  # drawn top-left
    # An agent at the east edge facing north: its blue arrow is on the right, pointing up.
    img = render_bev(
        BevLayers(spec, explored, None, agent=(9.0, 5.0, np.pi / 2)), size_px=100, crop=False
    )
    blue = (img == np.array(TOPDOWN["agent"], dtype=np.uint8)).all(axis=2)
    rr, cc = np.nonzero(blue)
    assert cc.mean() > 80 and rr.min() < 50 - 2


def test_bev_checks_layer_shapes_and_crops() -> None:
    spec = GridSpec((-5.0, -5.0), 0.05, (200, 200))
    with pytest.raises(ShapeError, match="explored"):
        render_bev(BevLayers(spec, np.zeros((10, 10), bool)))
    explored = np.zeros((200, 200), bool)
    explored[90:110, 80:120] = True  # 1 m (rows, along y) x 2 m (cols, along x)
    rel = np.random.default_rng(0).random((200, 200))
    img = render_bev(BevLayers(spec, explored, None, rel, goal=(0.0, 0.0, 0.0)), size_px=200)
    # Only the explored area plus the 1 m margin on each side is shown: 3 m x 4 m.
    assert img.shape[:2] == (150, 200)
    blank = render_bev(BevLayers(spec), size_px=64)  # nothing known: the whole grid
    assert blank.shape[:2] == (64, 64)


def test_video_sink_mp4_or_gif(tmp_path: Path) -> None:
    frames = [np.full((40, 60, 3), 20 * i, dtype=np.uint8) for i in range(5)]
    sink = VideoSink(tmp_path / "ep", fps=5)
    for f in frames:
        sink.add(f)
    path = sink.close()
    assert path is not None and path.stat().st_size > 0 and path.suffix in (".mp4", ".gif")
    with pytest.raises(ShapeError, match="size"):
        s = VideoSink(tmp_path / "x")
        s.add(frames[0])
        s.add(np.zeros((10, 10, 3), np.uint8))
    gif = VideoSink(tmp_path / "g", prefer="gif")
    gif.add(frames[0])
    gif.add(frames[1])
    assert gif.close() in (tmp_path / "g.gif", tmp_path / "g_frames")
    assert VideoSink(tmp_path / "none").close() is None
    with pytest.raises(ConfigError):
        VideoSink(tmp_path / "bad", fps=0)


def test_save_png_round_trip(tmp_path: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    img = np.zeros((4, 5, 3), np.uint8)
    img[0, 0] = (255, 0, 0)  # red in RGB
    p = save_png(tmp_path / "a.png", img)
    back = cv2.imread(str(p))[..., ::-1]
    assert (back == img).all()


class _FakeRerun(types.ModuleType):
    """Records the calls RerunLogger makes, with rerun's names."""

    def __init__(self) -> None:
        super().__init__("rerun")
        self.logged: list[tuple[str, Any]] = []
        self.saved: list[str] = []
        fake = self

        class Stream:
            def __init__(self, application_id: str, recording_id: str) -> None:
                self.times: list[int] = []

            def save(self, path: str) -> None:
                fake.saved.append(path)

            def set_time(self, timeline: str, *, sequence: int) -> None:
                self.times.append(sequence)

            def log(self, entity: str, value: Any, static: bool = False) -> None:
                fake.logged.append((entity, value))

            def flush(self) -> None:
                pass

        self.RecordingStream = Stream
        for name in ("Image", "DepthImage", "Transform3D", "Pinhole", "Points3D",
                     "LineStrips3D", "TextLog"):  # fmt: skip
            setattr(self, name, lambda *a, _n=name, **k: (_n, a, k))


def test_rerun_logger_logs_frames_poses_and_maps(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = _FakeRerun()
    monkeypatch.setitem(sys.modules, "rerun", fake)
    from anyimagenav.viz.rerun_log import RerunLogger

    intr = CameraIntrinsics.from_hfov(8, 6, 90.0)
    obs = Observation(np.zeros((6, 8, 3), np.uint8), np.ones((6, 8), np.float32), np.eye(4), intr)
    with RerunLogger(tmp_path / "rr" / "ep.rrd") as log:
        log.log_goal(np.zeros((6, 8, 3), np.uint8), np.eye(4))
        log.log_step(0, obs, state_text="EXPLORE", bev_rgb=np.zeros((5, 5, 3), np.uint8))
        log.log_step(1, obs, estimate_world_from_cam=np.eye(4))
    entities = [e for e, _ in fake.logged]
    for e in ("goal/image", "world/goal_gt", "world/camera", "world/camera/image/rgb",
              "world/camera/image/depth", "map/bev", "agent/state", "world/trajectory",
              "world/estimate"):  # fmt: skip
        assert e in entities, e
    assert fake.saved == [str(tmp_path / "rr" / "ep.rrd")]


def test_rerun_logger_without_rerun_names_the_extra(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ImportError
    from anyimagenav.viz.rerun_log import RerunLogger

    with pytest.raises(MissingDependencyError, match=r"anyimagenav\[viz\]"):
        RerunLogger(tmp_path / "x.rrd")
