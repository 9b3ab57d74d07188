"""Ground-truth causes of failure: what the agent saw, verified and accepted.

The evaluator's side of the failure funnel (``docs/results.md``): while an
episode runs, :class:`PoseLog` records the true camera pose of every frame the
agent is shown (a 4 x 4 matrix per step, nothing else); when it ends,
:func:`episode_funnel` computes from the simulator's ground truth, never shown
to the agent,

- how much of the goal view each frame overlapped
  (:func:`goal_overlap_fractions`: the goal photo's pixels, unprojected with the
  goal camera's true depth, that land inside the frame with a depth that agrees
  with the frame's own rendered depth),
- how close the agent came to the goal pose and with what heading,
- whether verification ran while an overlapping frame was in its window and
  what S_conf it got,
- whether a wrong pose was accepted, and which arrival checks it passed,

and the episode's stage of the funnel
(:func:`anyimagenav.eval.funnel.funnel_stage`). The agent's trace is read in
one place only, :func:`_verification_events`, so the reading follows the agent
when its structure changes.

The reprojection runs on a small probe image (``FunnelConfig.probe_width``
pixels wide) and only for frames whose frustum can hold goal points at all.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav.actions import AgentAction
from anyimagenav.errors import ConfigError
from anyimagenav.eval.funnel import funnel_stage
from anyimagenav.eval.metrics import heading_error_deg
from anyimagenav.geometry.camera import unproject_depth
from anyimagenav.geometry.transforms import yaw_of
from anyimagenav.navigation.cascade import CascadeConfig
from anyimagenav.navigation.events import EventKind
from anyimagenav.sim.base import GoalImage, Simulator
from anyimagenav.types import CameraIntrinsics, Observation

__all__ = [
    "FunnelConfig",
    "PoseLog",
    "VerificationEvent",
    "episode_funnel",
    "goal_overlap_fractions",
    "reprojected_fraction",
]


@dataclass(frozen=True, slots=True)
class FunnelConfig:
    """How the ground-truth funnel of an episode is computed."""

    seen_overlap: float = 0.2
    """A frame "saw" the goal when at least this fraction of the goal photo's pixels
    reproject into it with consistent depth."""
    probe_width: int = 48
    """Width in pixels of the probe renders (goal and frames; aspect kept)."""
    depth_tol_m: float = 0.05
    """Absolute depth tolerance of the consistency test."""
    depth_tol_rel: float = 0.03
    """Relative depth tolerance (of the reprojected depth), added to the absolute one."""
    max_renders: int = 250
    """Most frames rendered per episode (those whose frustum holds the most goal points)."""
    max_estimates: int = 10
    """Accepted estimates kept in the record (the first ones)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.seen_overlap <= 1.0:
            raise ConfigError("FunnelConfig.seen_overlap must be in (0, 1]")
        if not (isinstance(self.probe_width, int) and 8 <= self.probe_width <= 512):
            raise ConfigError("FunnelConfig.probe_width must be an integer in [8, 512]")
        if not (self.depth_tol_m >= 0 and self.depth_tol_rel >= 0):
            raise ConfigError("FunnelConfig depth tolerances must be >= 0")
        if not (isinstance(self.max_renders, int) and self.max_renders >= 1):
            raise ConfigError("FunnelConfig.max_renders must be a positive integer")
        if not (isinstance(self.max_estimates, int) and self.max_estimates >= 0):
            raise ConfigError("FunnelConfig.max_estimates must be a non-negative integer")


class PoseLog:
    """A :class:`Simulator` wrapper that keeps the true camera pose of every frame.

    ``poses[i]`` is the pose of the ``i``-th observation (0: the one ``reset``
    returns), i.e. of the frame the agent's ``i``-th ``act`` call saw.

    Args:
        sim: The simulator to wrap (the ground-truth accessors pass through).
    """

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        self.poses: list[NDArray[np.float64]] = []

    def reset(self, episode: Any) -> Observation:
        """Reset the wrapped simulator and start a new log."""
        obs = self.sim.reset(episode)
        self.poses = [np.array(self.sim.agent_world_from_cam(), dtype=np.float64)]
        return obs

    def step(self, action: AgentAction) -> Observation:
        """Apply ``action`` and log the new true pose."""
        obs = self.sim.step(action)
        self.poses.append(np.array(self.sim.agent_world_from_cam(), dtype=np.float64))
        return obs

    def goal_image(self) -> GoalImage:
        """The wrapped simulator's goal image."""
        return self.sim.goal_image()

    def agent_world_from_cam(self) -> NDArray[np.float64]:
        """Ground-truth agent camera pose."""
        return self.sim.agent_world_from_cam()

    def geodesic_distance_m(self, a_xy: ArrayLike, b_xy: ArrayLike) -> float:
        """Ground-truth geodesic distance."""
        return self.sim.geodesic_distance_m(a_xy, b_xy)

    def is_navigable(self, xy: ArrayLike) -> bool:
        """Ground-truth navigability."""
        return self.sim.is_navigable(xy)


@dataclass(frozen=True, slots=True)
class VerificationEvent:
    """One verification the agent ran, as the funnel needs it."""

    step: int
    """Index of the frame (trace step) at which it ran (0: the reset frame)."""
    window: tuple[int, ...]
    """Frame indices the verification saw (the short window)."""
    s_conf: float | None
    """Its Eq. 8 confidence."""
    accepted: bool
    """Whether verification accepted."""
    localized: bool
    """Whether a localization followed and was accepted."""
    arrival: bool
    """True for an arrival check (the confirmation before STOP)."""
    estimate_xy: tuple[float, float] | None = None
    """The estimate adopted at this step (after snapping), if one was."""
    estimate_yaw_rad: float | None = None
    """Its heading."""
    rejections: tuple[str, ...] = ()
    """Why this step's verification, localization or estimate was refused (the agent's
    notes), empty when nothing was."""


@dataclass(slots=True)
class _AgentAccount:
    events: list[VerificationEvent] = field(default_factory=list)
    """Every verification, in step order."""
    arrival_checks: list[tuple[int, bool]] = field(default_factory=list)
    """``(step, passed)`` of every arrival check (photometric or registration)."""
    stop_checks: list[str] = field(default_factory=list)
    """The arrival checks the final STOP passed (``"photometric"``, ``"registration"``)."""
    unconfirmed_why: str | None = None
    """Why the STOP ran no arrival check, when it ran none."""
    stopped: bool = False
    stop_reason: str = ""


_REJECTIONS = frozenset(
    {
        EventKind.VERIFICATION_REJECTED,
        EventKind.LOCALIZATION_REJECTED,
        EventKind.ESTIMATE_REJECTED,
        EventKind.SHORT_WINDOW_FAILED,
    }
)
_ADOPTED = frozenset({EventKind.ESTIMATE_NEW, EventKind.ESTIMATE_REFINED})
_ARRIVAL = frozenset(
    {
        EventKind.ARRIVAL_VIEW_MATCHED,
        EventKind.ARRIVAL_CONFIRMED,
        EventKind.ARRIVAL_REJECTED,
        EventKind.ARRIVAL_CHECK_ERROR,
    }
)


def _reason_key(note: str) -> str:
    """A rejection note without its numbers, so equal causes count together (for people:
    the notes' wording may change; the funnel's stages never read it)."""
    head = note.split(" (")[0] if note.startswith("estimate rejected") else note
    return re.sub(r"[-+]?\d+(\.\d+)?", "#", head)[:80]


def _verification_events(agent: Any) -> _AgentAccount:
    """Everything the funnel reads from the agent, in one place.

    This is the adapter to the reference agent's trace
    (:class:`anyimagenav.agent.trace.StepRecord`, one record per ``act`` call): the
    short window at a step is the ``keyframes.short_m`` newest frames (every
    observation enters the memory), an arrival check is a verification after
    ``ALIGN_HEADING`` in the same step, and arrival checks (photometric ones call no
    backend) and the checks passed at STOP (those of the last arrival check of the
    estimate it stopped on, also when it turned to the confirmed heading first) are
    read from the kinds of the steps' typed events
    (:class:`~anyimagenav.navigation.EventKind`), never from their wording.
    Repoint this function when the agent's structure changes.
    """
    from anyimagenav.agent.trace import NavState

    m = int(agent.config.keyframes.short_m)
    out = _AgentAccount(stop_reason=str(getattr(agent, "stop_reason", "")))
    # The checks the pursued estimate passed: a confirmed arrival may turn to the
    # confirming registration's heading first and stop a few steps later.
    passed_checks: list[str] = []
    for i, rec in enumerate(agent.trace):
        if rec.verified is not None:
            states = list(rec.states)
            # The arrival check runs after ALIGN_HEADING and overwrites the step's
            # verification fields (a search verification earlier in the step is lost).
            arrival = (
                NavState.ALIGN_HEADING in states
                and NavState.VERIFY in states[states.index(NavState.ALIGN_HEADING) :]
            )
            kinds = {e.kind for e in rec.events}
            adopted = bool(kinds & _ADOPTED)
            out.events.append(
                VerificationEvent(
                    step=i,
                    window=tuple(range(max(0, i - m + 1), i + 1)),
                    s_conf=None if rec.s_conf is None else float(rec.s_conf),
                    accepted=bool(rec.verified),
                    localized=bool(rec.localized),
                    arrival=arrival,
                    estimate_xy=rec.estimate_xy if adopted else None,
                    estimate_yaw_rad=rec.estimate_yaw_rad if adopted else None,
                    rejections=tuple(e.detail for e in rec.events if e.kind in _REJECTIONS),
                )
            )
        step_kinds = {e.kind for e in rec.events}
        if step_kinds & (_ADOPTED | {EventKind.ESTIMATE_DROPPED}):
            passed_checks = []  # another estimate, or none: its checks are still to come
        if step_kinds & _ARRIVAL:
            passed = EventKind.ARRIVAL_CONFIRMED in step_kinds or (
                EventKind.ARRIVAL_VIEW_MATCHED in step_kinds
                and EventKind.ARRIVAL_REJECTED not in step_kinds
            )
            out.arrival_checks.append((i, passed))
            passed_checks = []
            if passed:
                for e in rec.events:
                    if e.kind is EventKind.ARRIVAL_VIEW_MATCHED:
                        passed_checks.append("photometric")
                    elif e.kind is EventKind.ARRIVAL_CONFIRMED:
                        passed_checks.append("registration")
        if rec.action == "STOP" and not out.stopped:
            out.stopped = True
            out.stop_checks = list(passed_checks)
            if not out.stop_checks:
                ap, cascade = agent.config.approach, agent.config.cascade
                if not ap.confirm_on_arrival:
                    out.unconfirmed_why = "confirm_on_arrival off"
                elif len(out.arrival_checks) >= ap.max_confirmations:
                    out.unconfirmed_why = f"max_confirmations ({ap.max_confirmations}) used up"
                elif int(getattr(agent, "geometry_calls", 0)) >= _call_budget(agent, cascade):
                    out.unconfirmed_why = "geometry budget exhausted"
                else:
                    out.unconfirmed_why = out.stop_reason or "unknown"
    return out


def reprojected_fraction(
    points_world: NDArray[np.float64],
    n_goal_pixels: int,
    world_from_cam: NDArray[np.float64],
    intrinsics: CameraIntrinsics,
    depth: NDArray[np.floating[Any]] | None,
    *,
    depth_tol_m: float = 0.05,
    depth_tol_rel: float = 0.03,
) -> float:
    """Fraction of the goal photo's pixels that reproject into one frame.

    Args:
        points_world: (N, 3) goal pixels unprojected with their true depth (world).
        n_goal_pixels: Pixels of the goal probe image (the denominator; misses count
            as not overlapping).
        world_from_cam: (4, 4) the frame's true camera pose (OpenCV axes).
        intrinsics: The frame's intrinsics (of ``depth``'s size).
        depth: (H, W) the frame's true z-depth, or None to skip the depth test
            (then the fraction is an upper bound: points inside the frustum).
        depth_tol_m: Absolute depth tolerance.
        depth_tol_rel: Relative tolerance (of the reprojected depth), added.

    Returns:
        The fraction in [0, 1].
    """
    if n_goal_pixels <= 0 or len(points_world) == 0:
        return 0.0
    cam_from_world = np.linalg.inv(world_from_cam)
    pc = points_world @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
    z = pc[:, 2]
    front = z > 1e-6
    if not front.any():
        return 0.0
    pc, z = pc[front], z[front]
    u = intrinsics.fx * pc[:, 0] / z + intrinsics.cx
    v = intrinsics.fy * pc[:, 1] / z + intrinsics.cy
    inside = (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
    if depth is None:
        return float(inside.sum()) / n_goal_pixels
    ui = np.clip(u[inside].astype(np.int64), 0, intrinsics.width - 1)
    vi = np.clip(v[inside].astype(np.int64), 0, intrinsics.height - 1)
    d = np.asarray(depth, dtype=np.float64)[vi, ui]
    zi = z[inside]
    ok = np.isfinite(d) & (np.abs(d - zi) <= depth_tol_m + depth_tol_rel * zi)
    return float(ok.sum()) / n_goal_pixels


def _probe(intrinsics: CameraIntrinsics, width: int) -> CameraIntrinsics:
    w = min(width, intrinsics.width)
    h = max(1, round(w * intrinsics.height / intrinsics.width))
    return intrinsics.scaled(w, h)


def goal_overlap_fractions(
    renderer: Any,
    goal_world_from_cam: NDArray[np.float64],
    goal_intrinsics: CameraIntrinsics,
    frame_poses: Sequence[NDArray[np.float64]],
    frame_intrinsics: CameraIntrinsics,
    config: FunnelConfig | None = None,
) -> tuple[NDArray[np.float64], int]:
    """Ground-truth overlap of the goal view with each frame.

    The goal depth is rendered at the goal camera, unprojected to world points
    and projected into each frame with its true pose; a point counts when it lands
    in the image with a depth within tolerance of the frame's rendered depth there.
    Frames are first screened without rendering (the frustum fraction bounds the
    overlap from above); only the ``max_renders`` with the largest bound that could
    reach ``seen_overlap / 4`` are rendered, the others keep 0.

    Args:
        renderer: Anything with ``render(world_from_cam, intrinsics, mipmap=...)``
            returning ``(rgb, depth, primitive)`` (the built-in ray caster).
        goal_world_from_cam: (4, 4) the goal camera.
        goal_intrinsics: Its intrinsics.
        frame_poses: (4, 4) true pose of each frame.
        frame_intrinsics: The agent camera's intrinsics.
        config: Probe size and tolerances.

    Returns:
        ``(fractions (F,), frames rendered)``.
    """
    cfg = config if config is not None else FunnelConfig()
    n = len(frame_poses)
    out = np.zeros(n, dtype=np.float64)
    if n == 0:
        return out, 0
    gk = _probe(goal_intrinsics, cfg.probe_width)
    _, gdepth, _ = renderer.render(goal_world_from_cam, gk, mipmap=False)
    pts, _ = unproject_depth(np.asarray(gdepth, dtype=np.float64), gk, goal_world_from_cam)
    n_pix = gk.width * gk.height
    fk = _probe(frame_intrinsics, cfg.probe_width)
    bound = np.array([reprojected_fraction(pts, n_pix, p, fk, None) for p in frame_poses])
    cand = np.flatnonzero(bound >= cfg.seen_overlap / 4)
    if len(cand) > cfg.max_renders:
        cand = cand[np.argsort(-bound[cand], kind="stable")[: cfg.max_renders]]
    for i in (int(c) for c in cand):
        _, depth, _ = renderer.render(frame_poses[i], fk, mipmap=False)
        out[i] = reprojected_fraction(
            pts, n_pix, frame_poses[i], fk, depth,
            depth_tol_m=cfg.depth_tol_m, depth_tol_rel=cfg.depth_tol_rel,
        )  # fmt: skip
    return out, len(cand)


def episode_funnel(
    agent: Any,
    poses: Sequence[NDArray[np.float64]],
    renderer: Any,
    goal: GoalImage,
    frame_intrinsics: CameraIntrinsics,
    *,
    success: bool,
    success_distance_m: float,
    final_estimate_error_m: float | None,
    config: FunnelConfig | None = None,
) -> dict[str, Any]:
    """The per-episode funnel fields (JSON-able), stored in the record's ``extra``.

    Args:
        agent: The reference agent after the episode (read through
            :func:`_verification_events` only).
        poses: True pose of each frame the agent saw (:attr:`PoseLog.poses`).
        renderer: The scene's ray caster (ground truth).
        goal: The episode's goal image (its true pose and intrinsics).
        frame_intrinsics: The agent camera's intrinsics.
        success: Whether the episode succeeded.
        success_distance_m: The success radius (an estimate farther off is wrong).
        final_estimate_error_m: The final estimate's position error, if any.
        config: Probe and thresholds.

    Returns:
        A dict; see ``docs/results.md`` ("the failure funnel") for the keys.
    """
    cfg = config if config is not None else FunnelConfig()
    account = _verification_events(agent)
    gt = goal.world_from_cam_gt
    gxy, gyaw = gt[:2, 3], yaw_of(gt)
    overlap, rendered = goal_overlap_fractions(
        renderer, gt, goal.intrinsics, poses, frame_intrinsics, cfg
    )
    seen_mask = overlap >= cfg.seen_overlap
    if len(poses):
        dist = np.array([float(np.hypot(*(p[:2, 3] - gxy))) for p in poses])
        k = int(np.argmin(dist))
        closest_m, closest_step = float(dist[k]), k
        closest_head = heading_error_deg(yaw_of(poses[k]), gyaw)
        near = np.flatnonzero(dist <= success_distance_m)
        best_head = (
            min(heading_error_deg(yaw_of(poses[int(i)]), gyaw) for i in near) if len(near) else None
        )
    else:
        closest_m, closest_step, closest_head, best_head = math.inf, -1, math.nan, None

    def window_overlap(ev: VerificationEvent) -> float:
        idx = [i for i in ev.window if i < len(overlap)]
        return float(overlap[idx].max()) if idx else 0.0

    searches = [e for e in account.events if not e.arrival]
    on_goal = [e for e in searches if window_overlap(e) >= cfg.seen_overlap]
    confs = [e.s_conf for e in on_goal if e.s_conf is not None]
    reasons = Counter(_reason_key(n) for e in on_goal for n in e.rejections)
    estimates: list[dict[str, Any]] = []
    correct = wrong = False
    for e in account.events:
        if e.estimate_xy is None:
            continue
        err = float(np.hypot(e.estimate_xy[0] - gxy[0], e.estimate_xy[1] - gxy[1]))
        ok = err <= success_distance_m
        correct |= ok
        wrong |= not ok
        if len(estimates) < cfg.max_estimates:
            estimates.append(
                {
                    "step": e.step,
                    "error_m": round(err, 4),
                    "heading_error_deg": None
                    if e.estimate_yaw_rad is None
                    else round(heading_error_deg(e.estimate_yaw_rad, gyaw), 2),
                    "agent_to_goal_m": round(float(np.hypot(*(poses[e.step][:2, 3] - gxy))), 3)
                    if e.step < len(poses)
                    else None,
                    "window_overlap": round(window_overlap(e), 3),
                    "s_conf": e.s_conf,
                }
            )
    stopped_wrong = (
        account.stopped
        and final_estimate_error_m is not None
        and final_estimate_error_m > success_distance_m
    )
    fields: dict[str, Any] = {
        "frames": len(poses),
        "frames_rendered": int(rendered),
        "max_overlap": round(float(overlap.max()) if len(overlap) else 0.0, 4),
        "max_overlap_step": int(np.argmax(overlap)) if len(overlap) else None,
        "seen": bool(seen_mask.any()),
        "first_seen_step": int(np.argmax(seen_mask)) if seen_mask.any() else None,
        "frames_seen": int(seen_mask.sum()),
        "closest_m": round(closest_m, 4),
        "closest_step": closest_step,
        "closest_heading_error_deg": round(closest_head, 2),
        "best_heading_error_in_radius_deg": None if best_head is None else round(best_head, 2),
        "n_verifications": len(searches),
        "n_verifications_on_goal": len(on_goal),
        "best_s_conf_on_goal": max(confs) if confs else None,
        "n_accepted_on_goal": sum(e.accepted for e in on_goal),
        "rejections_on_goal": dict(reasons.most_common(5)),
        "n_arrival_checks": len(account.arrival_checks),
        "n_arrival_checks_failed": sum(not ok for _, ok in account.arrival_checks),
        "estimates": estimates,
        "correct_estimate": bool(correct),
        "wrong_estimate": bool(wrong),
        "stopped_on_wrong_estimate": bool(stopped_wrong),
        "stop_checks": list(account.stop_checks) if account.stopped else None,
        "stop_unconfirmed_why": account.unconfirmed_why,
        "stop_reason": account.stop_reason,
    }
    fields["stage"] = funnel_stage(fields, success=success)
    return fields


def _call_budget(agent: object, cascade: CascadeConfig) -> int:
    """The budget the agent's guard runs with (decided for its step budget), else the config's."""
    guard = getattr(agent, "guard", None)
    config = getattr(guard, "config", None)
    return int(config.call_budget if isinstance(config, CascadeConfig) else cascade.call_budget)
