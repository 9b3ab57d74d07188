"""Bring your own geometry backend: write it, check it, register it, use it by name.

A geometry backend is any class with a string ``name`` and
``infer(views) -> MultiViewPrediction``. There is no base class to inherit. This one is
deliberately tiny. It poses the goal photo at the keyframe that looks most like it (the
normalised cross-correlation of small grey thumbnails), so it is metric and already in the
world frame (``frame="world"``), like the built-in weight-free backend, only much coarser.
The script
  1. runs the conformance check ``anyimagenav.testing.check_geometry_backend`` on it,
  2. registers it at run time under a name (``anyimagenav.backends.registry.register``),
  3. runs the reference agent with ``AgentConfig(backends=BackendsConfig(geometry=NAME))`` on a
     built-in scene and prints the metrics.

To ship a backend in your own package instead, declare an entry point in its pyproject.toml.
Every process then finds it by name, including the workers of ``anyimagenav eval --executor
process|ray``, which do not see registrations made at run time in your script:

    [project.entry-points."anyimagenav.backends"]
    nearest-keyframe = "my_package.geometry:NearestKeyframeGeometry"

Run:  python examples/06_bring_your_own_backend.py [--out DIR] [--max-steps N] [--quick]
Writes DIR/result.json (default DIR = out/06_bring_your_own_backend).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from anyimagenav.backends import registry
from anyimagenav.backends.base import GeometryView, MultiViewPrediction
from anyimagenav.errors import BackendError, ShapeError
from anyimagenav.types import CameraIntrinsics

NAME = "nearest-keyframe"


def _thumbnail(rgb: np.ndarray, size: int = 16) -> np.ndarray:
    """Zero-mean, unit-norm grey thumbnail (box-averaged), for cross-correlation."""
    grey = rgb.astype(np.float64).mean(axis=2)
    h, w = (grey.shape[0] // size) * size, (grey.shape[1] // size) * size
    if h == 0 or w == 0:
        raise ShapeError("rgb", f"an image of at least {size}x{size} pixels", rgb.shape)
    small = grey[:h, :w].reshape(size, h // size, size, w // size).mean(axis=(1, 3))
    small -= small.mean()
    norm = float(np.linalg.norm(small))
    out: np.ndarray = small / norm if norm > 0 else small
    return out


class NearestKeyframeGeometry:
    """Pose the goal at its most similar keyframe (a toy, metric, world-frame backend).

    Args:
        min_ncc: Below this best correlation the goal is reported as not posed.
    """

    name = NAME

    def __init__(self, min_ncc: float = 0.5) -> None:
        self.min_ncc = float(min_ncc)

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        # Validate with the library's errors: the conformance check sends bad input on purpose.
        if not isinstance(views, Sequence) or len(views) == 0:
            raise BackendError(f"{self.name}: infer() needs at least one view")
        for i, v in enumerate(views):
            if not isinstance(v, GeometryView):
                raise ShapeError(f"views[{i}]", "a GeometryView", type(v).__name__)
        posed = [i for i, v in enumerate(views) if v.world_from_cam is not None]
        if not posed:
            raise BackendError(f"{self.name}: needs keyframes with a recorded world_from_cam")
        thumbs = [_thumbnail(v.rgb) for v in views]
        n = len(views)
        poses = np.tile(np.eye(4), (n, 1, 1))
        valid = np.ones(n, dtype=bool)
        for i in posed:  # keyframes keep their recorded poses: the "world" frame contract
            poses[i] = views[i].world_from_cam
        for q in (i for i in range(n) if views[i].world_from_cam is None):
            ncc = [float((thumbs[q] * thumbs[k]).sum()) for k in posed]
            best = int(np.argmax(ncc))
            if ncc[best] >= self.min_ncc:
                poses[q] = views[posed[best]].world_from_cam
            else:
                valid[q] = False  # an invalid view's pose stays the identity
        # Eq. 7-8 inputs: each view's similarity to the reference view 0.
        feature_scores = np.array([float((t * thumbs[0]).sum()) for t in thumbs])
        intrinsics = tuple(
            v.intrinsics
            if v.intrinsics is not None
            else CameraIntrinsics.from_hfov(v.rgb.shape[1], v.rgb.shape[0], 90.0)
            for v in views
        )
        return MultiViewPrediction(
            world_from_cam=poses,
            intrinsics=intrinsics,
            frame="world",
            pose_valid=valid,
            feature_scores=feature_scores,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/06_bring_your_own_backend"))
    parser.add_argument("--seed", type=int, default=0, help="scene and episode seed")
    parser.add_argument("--max-steps", type=int, default=150, help="agent step budget")
    parser.add_argument("--quick", action="store_true", help="a short episode (for CI)")
    args = parser.parse_args()
    if args.quick:
        args.max_steps = 40

    # 1. The conformance check: shapes, the "world" frame contract (keyframes keep their
    #    poses), determinism, rejection of an empty view list. The pose-accuracy part is
    #    skipped (pose_tolerance=None): this toy is only as accurate as the keyframe spacing.
    from anyimagenav.testing import check_geometry_backend, make_geometry_case, pose_error

    backend = NearestKeyframeGeometry()
    check_geometry_backend(backend, metric_world=True, pose_tolerance=None)
    case = make_geometry_case(seed=1, n_keyframes=6)
    pred = backend.infer(list(case.views))
    pos_err, rot_err = pose_error(pred.world_from_cam[-1], case.world_from_cam[-1])
    print(
        f"conformance check passed; on a synthetic room the goal is off by {pos_err:.2f} m, {rot_err:.0f} deg"
    )

    # 2. Register it under a name (overwrite=True so the script can run twice in one process).
    registry.register(NAME, NearestKeyframeGeometry, kind="geometry", overwrite=True)
    assert NAME in registry.available("geometry")

    # 3. Use it by name: the agent config stays plain data.
    from anyimagenav.agent import AgentConfig, AnyImageNavAgent, BackendsConfig
    from anyimagenav.eval import run_episode
    from anyimagenav.sim import (
        MeshSimulator,
        ProceduralScene,
        ProceduralSceneConfig,
        SensorConfig,
        SimConfig,
        generate_episodes,
    )

    small = ProceduralSceneConfig(width_range_m=(6.0, 7.0), depth_range_m=(5.0, 6.0), max_rooms=3)
    scene = ProceduralScene(seed=args.seed, config=small)
    sim_config = SimConfig(sensor=SensorConfig(width=128, height=128))
    episode = generate_episodes(
        scene, count=1, seed=args.seed, difficulties=("easy",), sim_config=sim_config
    )[0]
    config = AgentConfig(
        backends=BackendsConfig(geometry=NAME, geometry_options={"min_ncc": 0.5}),
        max_steps=args.max_steps,
    )
    agent = AnyImageNavAgent(config)
    print(f"agent geometry backend: {agent.geometry_backend.name!r}")
    result = run_episode(MeshSimulator(scene, sim_config), episode, agent, success_distance_m=1.0)
    summary = {
        "backend": NAME,
        "conformance": "passed",
        "synthetic_goal_error_m": pos_err,
        "episode_id": result.episode_id,
        "success": result.success,
        "eps_pos_m": result.eps_pos_m,
        "eps_head_deg": result.eps_head_deg,
        "steps": result.steps,
        "geometry_calls": result.geometry_calls,
        "estimate_error_m": result.estimate_error_m,
        "failure": result.failure,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "result.json").write_text(json.dumps(summary, indent=2))
    print(
        f"episode {result.episode_id}: success={result.success}, eps_pos={result.eps_pos_m:.2f} m, "
        f"{result.geometry_calls} calls to {NAME!r}; report in {args.out / 'result.json'}"
    )


if __name__ == "__main__":
    main()
