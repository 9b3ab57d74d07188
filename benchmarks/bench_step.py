"""Per-step cost of the exploration loop: occupancy update + relevance update +
frontier extraction + scoring + planning, on a 24 m x 24 m map (480 x 480
cells) with 256 x 256 depth along a recorded trajectory, against a naive
baseline in the same run (full-map FMM and full-map EDT recomputed every step).

The trajectory is recorded first (the agent explores a synthetic apartment
with the fast pipeline), then both pipelines replay the same observations.
Map updates are shared (the same code in both); what differs is the planning
side: the fast pipeline crops the agent's distance field to the explored
area's bounding box (on 2x coarser cells) and plans inside the ellipse that the
frontier's geodesic distance bounds, the baseline marches and transforms the
whole map every step. Path lengths are compared for the
same target on the same map.

Run:  python benchmarks/bench_step.py [--steps 80] [--profile]
The final line is one JSON object with the keys ``step_median_ms``,
``step_p90_ms``, ``baseline_median_ms``, ``baseline_p90_ms``, ``speedup``,
``path_length_ratio`` (wall clock), plus ``cpu_*`` twins from the process CPU
clock, which is the meaningful figure on a shared, oversubscribed machine.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import pstats
import time

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import DiscreteAction
from anyimagenav.exploration import FrontierScorer
from anyimagenav.geometry import look_at
from anyimagenav.mapping import (
    OccupancyMap,
    OccupancyMapConfig,
    RelevanceMap,
    extract_frontiers,
    heading_deviation_deg,
)
from anyimagenav.planning import PlanResult, SafeFMMPlanner, SafeFMMPlannerConfig
from anyimagenav.types import CameraIntrinsics, Observation

Box = tuple[float, float, float, float, float, float]
CAM_H = 0.88
RADIUS = 0.18


def apartment() -> list[Box]:
    """A 12 m x 9 m flat: outer walls, two inner walls with doors, some furniture."""
    t, h = 0.1, 2.5
    b: list[Box] = [
        (-6.0, 6.0, -4.5, -4.5 + t, 0, h),
        (-6.0, 6.0, 4.5 - t, 4.5, 0, h),
        (-6.0, -6.0 + t, -4.5, 4.5, 0, h),
        (6.0 - t, 6.0, -4.5, 4.5, 0, h),
        # inner wall x = 0 with a 1 m door at y in [-1, 0]
        (-0.05, 0.05, -4.5, -1.0, 0, h),
        (-0.05, 0.05, 0.0, 4.5, 0, h),
        # inner wall y = 1.5 on the east side with a door at x in [3, 4]
        (0.0, 3.0, 1.45, 1.55, 0, h),
        (4.0, 6.0, 1.45, 1.55, 0, h),
        # furniture
        (-5.0, -3.8, 2.5, 3.8, 0, 0.75),
        (-2.5, -1.5, -3.5, -2.0, 0, 0.45),
        (2.0, 3.5, -3.0, -2.0, 0, 0.8),
        (4.5, 5.5, 3.0, 4.0, 0, 1.8),
    ]
    return b


def render_depth(
    pose: NDArray[np.float64], k: CameraIntrinsics, boxes: list[Box], rays_cam: NDArray[np.float64]
) -> NDArray[np.float32]:
    d = rays_cam @ pose[:3, :3].T
    o = pose[:3, 3]
    t = np.full(d.shape[0], np.inf)
    down = d[:, 2] < -1e-9
    t[down] = -o[2] / d[down, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        for bx in boxes:
            lo, hi = np.array(bx[0::2]), np.array(bx[1::2])
            t1, t2 = (lo - o) / d, (hi - o) / d
            tmin = np.nanmax(np.minimum(t1, t2), axis=1)
            tmax = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (tmax >= tmin) & (tmin > 0) & (tmin < t)
            t[hit] = tmin[hit]
    t[~np.isfinite(t) | (t > 10.0)] = 0.0
    return t.reshape(k.height, k.width).astype(np.float32)


def collides(xy: NDArray[np.float64], boxes: list[Box]) -> bool:
    for bx in boxes:
        if bx[5] < 0.1:
            continue
        dx = max(bx[0] - xy[0], 0.0, xy[0] - bx[1])
        dy = max(bx[2] - xy[1], 0.0, xy[1] - bx[3])
        if math.hypot(dx, dy) < RADIUS:
            return True
    return False


def path_length(res: PlanResult) -> float:
    p = res.path_xy
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if p.shape[0] > 1 else 0.0


class Pipeline:
    """The planning side of one step (after the map updates)."""

    def __init__(self, naive: bool) -> None:
        self.naive = naive
        cfg = SafeFMMPlannerConfig(
            window_margin_m=None if naive else 3.0, narrow_band_factor=None if naive else 1.5
        )
        self.planner = SafeFMMPlanner(cfg)
        self.scorer = FrontierScorer()

    def step(
        self,
        occ: OccupancyMap,
        rel: RelevanceMap,
        xy: NDArray[np.float64],
        yaw: float,
        target_override: NDArray[np.float64] | None = None,
    ) -> tuple[PlanResult | None, NDArray[np.float64] | None]:
        obst, spec = occ.obstacles, occ.spec
        region = None if self.naive else occ.explored
        dist = self.planner.distance_from(
            obst, spec, xy, region=region, downsample=1 if self.naive else 2
        )
        fr = extract_frontiers(
            occ.explored, occ.traversable, spec, relevance=rel.value, distance_field=dist
        )
        choice = self.scorer.select(fr, xy, None, heading_deviation_deg(xy, yaw, fr))
        target = target_override
        if target is None and choice.frontier is not None:
            target = choice.frontier.waypoint_xy
        if target is None:
            return None, None
        # The fast pipeline passes the frontier's geodesic D as a search bound.
        hint = None
        if not self.naive and choice.frontier is not None and target_override is None:
            hint = choice.frontier.distance_m
        return self.planner.plan(obst, spec, xy, yaw, target, geodesic_hint_m=hint), target


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--profile", action="store_true", help="cProfile the fast pipeline")
    args = ap.parse_args()

    boxes = apartment()
    k = CameraIntrinsics.from_hfov(256, 256, 90.0)
    j, i = np.meshgrid(np.arange(256) + 0.5, np.arange(256) + 0.5)
    rays = np.stack([(j - k.cx) / k.fx, (i - k.cy) / k.fy, np.ones_like(j)], -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    occ_cfg = OccupancyMapConfig(initial_size_m=24.0)

    # 1. Record a trajectory with the fast pipeline.
    xy, yaw = np.array([-4.0, -3.0]), 0.3
    occ, rel, fast = OccupancyMap(occ_cfg), RelevanceMap(), Pipeline(naive=False)
    frames: list[tuple[Observation, NDArray[np.float64], NDArray[np.float64], float]] = []
    for _ in range(args.steps):
        eye = np.array([xy[0], xy[1], CAM_H])
        pose = look_at(eye, eye + np.array([math.cos(yaw), math.sin(yaw), 0.0]))
        depth = render_depth(pose, k, boxes, rays)
        obs = Observation(np.zeros((256, 256, 3), np.uint8), depth, pose, k)
        relevance = rng.random((16, 16))
        frames.append((obs, relevance, xy.copy(), yaw))
        occ.update(obs)
        rel.update(obs, relevance, occupancy=occ)
        res, _ = fast.step(occ, rel, xy, yaw)
        act = DiscreteAction.TURN_LEFT if res is None or not res.ok else res.action
        if act is DiscreteAction.MOVE_FORWARD:
            nxt = xy + 0.25 * np.array([math.cos(yaw), math.sin(yaw)])
            if not collides(nxt, boxes):
                xy = nxt
        elif act is DiscreteAction.TURN_LEFT or act is DiscreteAction.STOP:
            yaw += math.radians(30)
        elif act is DiscreteAction.TURN_RIGHT:
            yaw -= math.radians(30)
    print(
        f"recorded {len(frames)} steps; final explored {occ.explored.mean() * 100:.1f} % of "
        f"{occ.spec.shape[0]}x{occ.spec.shape[1]} cells"
    )

    # 2. Replay: shared map updates, then fast and naive planning on the same state.
    occ, rel = OccupancyMap(occ_cfg), RelevanceMap()
    fast, naive = Pipeline(naive=False), Pipeline(naive=True)
    t_fast, t_naive, ratios = [], [], []
    c_fast, c_naive = [], []
    prof = cProfile.Profile() if args.profile else None
    for obs, relevance, fxy, fyaw in frames:
        t0, c0 = time.perf_counter(), time.process_time()
        occ.update(obs)
        rel.update(obs, relevance, occupancy=occ)
        _ = occ.traversable
        t_upd, c_upd = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        if prof is not None:
            prof.enable()
        res_f, target = fast.step(occ, rel, fxy, fyaw)
        if prof is not None:
            prof.disable()
        t_f, c_f = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        res_n, _ = naive.step(occ, rel, fxy, fyaw, target_override=target)
        t_n, c_n = time.perf_counter() - t0, time.process_time() - c0
        t_fast.append((t_upd + t_f) * 1e3)
        t_naive.append((t_upd + t_n) * 1e3)
        c_fast.append((c_upd + c_f) * 1e3)
        c_naive.append((c_upd + c_n) * 1e3)
        if res_f is not None and res_n is not None and res_f.ok and res_n.ok:
            lf, ln = path_length(res_f), path_length(res_n)
            if ln > 0.3:
                ratios.append(lf / ln)

    if prof is not None:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(18)
    tf, tn = np.array(t_fast), np.array(t_naive)
    out = {
        "step_median_ms": round(float(np.median(tf)), 2),
        "step_p90_ms": round(float(np.percentile(tf, 90)), 2),
        "baseline_median_ms": round(float(np.median(tn)), 2),
        "baseline_p90_ms": round(float(np.percentile(tn, 90)), 2),
        "speedup": round(float(np.median(tn) / np.median(tf)), 2),
        "path_length_ratio": round(float(np.median(ratios)), 4) if ratios else None,
        # Process CPU time: the honest figure on a shared, oversubscribed machine
        # (the code is single-threaded, so it is what the wall time is when idle).
        "cpu_step_median_ms": round(float(np.median(c_fast)), 2),
        "cpu_step_p90_ms": round(float(np.percentile(c_fast, 90)), 2),
        "cpu_baseline_median_ms": round(float(np.median(c_naive)), 2),
        "cpu_speedup": round(float(np.median(c_naive) / np.median(c_fast)), 2),
    }
    print(f"fast  : median {out['step_median_ms']} ms, p90 {out['step_p90_ms']} ms per step")
    print(
        f"naive : median {out['baseline_median_ms']} ms, p90 {out['baseline_p90_ms']} ms per step"
    )
    if ratios:
        print(
            f"path length fast/naive over {len(ratios)} plans: median {np.median(ratios):.4f}, "
            f"max {max(ratios):.4f}"
        )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
