"""Backend costs and weight-free registration accuracy.

1. The weight-free geometry backend on its own generated cases
   (:func:`anyimagenav.testing.make_geometry_case`: 8 keyframes 0.5-2 m and
   up to 45 deg from the goal, 256 x 256): median latency with a cold feature
   cache (every image's SIFT computed; the honest per-call cost), with a warm
   cache (a sliding window re-uses the goal and most keyframes), each as
   wall-clock and process-CPU time, and with
   unknown goal intrinsics (field-of-view search); goal position / rotation /
   yaw error; acceptance rate; false acceptances of photos of another room.
2. The same on the built-in simulator's ProceduralScene when open3d is installed.
3. The hand-crafted feature backend's latency at 256 x 256.
4. The neural adapters' overhead outside the network, where their packages are
   installed: each adapter runs on a tiny random (DINOv2, CLIP) or the packaged
   (EfficientNet-Lite0) model; forward hooks on every submodule give the span
   spent inside the network, the rest of the call is the adapter's overhead
   (input checks, resizing, normalisation, output conversion). VGGT and Pi3
   are not installable from the package index and are skipped when absent.

Run:  python benchmarks/bench_backends.py [--cases 12] [--repeats 3] [--no-builtin]
The final line is one JSON object with at least ``weightfree_8kf_256_ms``,
``weightfree_pos_err_m_median`` and ``weightfree_yaw_err_deg_median``.
Timings on a shared CPU are noisy; the script reports medians.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from anyimagenav.backends.base import GeometryView
from anyimagenav.backends.features.handcrafted import HandcraftedFeatures
from anyimagenav.backends.geometry.weightfree import WeightFreeGeometry
from anyimagenav.testing import (
    SyntheticRoom,
    make_geometry_case,
    pose_error,
    yaw_error_deg,
)

SIZE = (256, 256)


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    return _median_wall_cpu_ms(fn, repeats)[0]


def _median_wall_cpu_ms(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall-clock and process-CPU milliseconds of ``fn()`` (CPU time is the
    better estimate of the uncontended cost on a shared machine)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def bench_weightfree(n_cases: int, repeats: int) -> dict[str, Any]:
    room = SyntheticRoom.generate(1000)
    other = SyntheticRoom.generate(2000)
    cold = WeightFreeGeometry(feature_cache_size=0)
    warm = WeightFreeGeometry()
    cold_ms, cold_cpu_ms, warm_ms, warm_cpu_ms, fov_ms = [], [], [], [], []
    pos, rot, yaw, hfov_err = [], [], [], []
    accepted = false_accepts = 0
    for seed in range(n_cases):
        case = make_geometry_case(seed, n_keyframes=8, image_size=SIZE, room=room)
        views = list(case.views)
        wall, cpu = _median_wall_cpu_ms(lambda v=views: cold.infer(v), repeats)
        cold_ms.append(wall)
        cold_cpu_ms.append(cpu)
        warm.infer(views)
        wall, cpu = _median_wall_cpu_ms(lambda v=views: warm.infer(v), repeats)
        warm_ms.append(wall)
        warm_cpu_ms.append(cpu)
        pred = cold.infer(views)
        if pred.pose_valid[-1]:  # type: ignore[index]
            accepted += 1
            p, r = pose_error(pred.world_from_cam[-1], case.world_from_cam[-1])
            pos.append(p)
            rot.append(r)
            yaw.append(yaw_error_deg(pred.world_from_cam[-1], case.world_from_cam[-1]))
        hfov = 55.0 + 50.0 * (seed % 5) / 4.0  # 55 ... 105 deg
        fov_case = make_geometry_case(
            seed,
            n_keyframes=8,
            image_size=SIZE,
            room=room,
            goal_hfov_deg=hfov,
            goal_intrinsics_known=False,
        )
        t0 = time.perf_counter()
        fov_pred = cold.infer(list(fov_case.views))
        fov_ms.append(1e3 * (time.perf_counter() - t0))
        if fov_pred.pose_valid[-1]:  # type: ignore[index]
            hfov_err.append(abs(fov_pred.intrinsics[-1].hfov_deg - hfov))
        photo = make_geometry_case(seed, n_keyframes=8, image_size=SIZE, room=room, goal_room=other)
        false_accepts += bool(cold.infer(list(photo.views)).pose_valid[-1])  # type: ignore[index]
    return {
        "weightfree_8kf_256_ms": float(np.median(cold_ms)),
        "weightfree_8kf_256_cpu_ms": float(np.median(cold_cpu_ms)),
        "weightfree_8kf_256_cached_ms": float(np.median(warm_ms)),
        "weightfree_8kf_256_cached_cpu_ms": float(np.median(warm_cpu_ms)),
        "weightfree_8kf_256_fov_search_ms": float(np.median(fov_ms)),
        "weightfree_pos_err_m_median": float(np.median(pos)) if pos else math.nan,
        "weightfree_rot_err_deg_median": float(np.median(rot)) if rot else math.nan,
        "weightfree_yaw_err_deg_median": float(np.median(yaw)) if yaw else math.nan,
        "weightfree_pos_err_m_p90": float(np.percentile(pos, 90)) if pos else math.nan,
        "weightfree_accept_rate": accepted / n_cases,
        "weightfree_fov_search_hfov_err_deg_median": (
            float(np.median(hfov_err)) if hfov_err else math.nan
        ),
        "weightfree_fov_search_accept_rate": len(hfov_err) / n_cases,
        "weightfree_other_room_false_accept_rate": false_accepts / n_cases,
        "weightfree_cases": n_cases,
    }


def bench_weightfree_builtin(n_goals: int) -> dict[str, Any]:
    try:
        import open3d  # noqa: F401

        from anyimagenav.sim import MeshSimulator, ProceduralScene, camera_world_from_cam
    except ImportError as exc:
        print(f"built-in scene: skipped ({exc})")
        return {}
    sim = MeshSimulator(ProceduralScene(seed=0))
    nav = sim.navigability
    free = nav.largest_component()
    height = sim.config.sensor.height_m
    k = sim.intrinsics
    rng = np.random.default_rng(0)
    backend = WeightFreeGeometry(feature_cache_size=0)
    pos, yaw, wrong = [], [], 0
    done = tries = 0
    while done < n_goals and tries < 50 * n_goals:
        tries += 1
        p = nav.sample_cells(rng, free, 1)[0]
        heading = rng.uniform(-math.pi, math.pi)
        goal = camera_world_from_cam([p[0], p[1], height], heading)
        goal_rgb, goal_depth = sim.render(goal)
        seen = goal_depth[goal_depth > 0]
        if seen.size < 0.9 * goal_depth.size or np.median(seen) < 1.2:
            continue
        target = goal[:3, 3] + goal[:3, 2] * min(float(np.median(seen)), 3.0)
        keyframes: list[GeometryView] = []
        for _ in range(200):
            if len(keyframes) == 8:
                break
            r, a = rng.uniform(0.5, 2.0), rng.uniform(-math.pi, math.pi)
            q = p + r * np.array([math.cos(a), math.sin(a)])
            if not nav.is_navigable(q):
                continue
            kyaw = math.atan2(target[1] - q[1], target[0] - q[0]) + rng.normal(0.0, 0.1)
            if abs((kyaw - heading + math.pi) % (2 * math.pi) - math.pi) > math.radians(45.0):
                continue
            pose = camera_world_from_cam([q[0], q[1], height], kyaw)
            rgb, depth = sim.render(pose)
            if depth[depth.shape[0] // 2, depth.shape[1] // 2] < 0.7 * np.linalg.norm(
                target - pose[:3, 3]
            ):
                continue
            keyframes.append(
                GeometryView(rgb=rgb, depth_m=depth, intrinsics=k, world_from_cam=pose)
            )
        if len(keyframes) < 8:
            continue
        done += 1
        pred = backend.infer([*keyframes, GeometryView(rgb=goal_rgb, intrinsics=k)])
        if pred.pose_valid[-1]:  # type: ignore[index]
            e = pose_error(pred.world_from_cam[-1], goal)[0]
            pos.append(e)
            yaw.append(yaw_error_deg(pred.world_from_cam[-1], goal))
            wrong += e > 0.25
    return {
        "weightfree_builtin_pos_err_m_median": float(np.median(pos)) if pos else math.nan,
        "weightfree_builtin_yaw_err_deg_median": float(np.median(yaw)) if yaw else math.nan,
        "weightfree_builtin_accept_rate": len(pos) / max(done, 1),
        "weightfree_builtin_wrong_accept_rate": wrong / max(done, 1),
        "weightfree_builtin_goals": done,
    }


def bench_handcrafted(repeats: int) -> dict[str, Any]:
    rgb = make_geometry_case(0, n_keyframes=1, image_size=SIZE).views[0].rgb
    feats = HandcraftedFeatures()
    feats.extract(rgb)
    return {"handcrafted_256_ms": _median_ms(lambda: feats.extract(rgb), max(repeats, 10))}


class _NetworkSpan:
    """Forward hooks on every submodule: the wall-clock span spent inside the network."""

    def __init__(self, model: Any) -> None:
        self.start = math.inf
        self.end = -math.inf
        self.handles = []
        for module in model.modules():
            self.handles.append(module.register_forward_pre_hook(self._pre))
            self.handles.append(module.register_forward_hook(self._post))

    def _pre(self, *_: object) -> None:
        self.start = min(self.start, time.perf_counter())

    def _post(self, *_: object) -> None:
        self.end = max(self.end, time.perf_counter())

    def reset(self) -> None:
        self.start, self.end = math.inf, -math.inf

    def close(self) -> None:
        for h in self.handles:
            h.remove()


def _adapter_overhead(
    name: str, build: Callable[[], tuple[Any, Any]], call: Callable[[Any], object], repeats: int
) -> dict[str, Any]:
    try:
        adapter, model = build()
    except ImportError as exc:
        print(f"{name}: skipped ({exc})")
        return {}
    span = _NetworkSpan(model)
    call(adapter)  # warm-up
    totals, nets = [], []
    for _ in range(max(repeats, 5)):
        span.reset()
        t0 = time.perf_counter()
        call(adapter)
        total = time.perf_counter() - t0
        totals.append(total)
        nets.append(max(0.0, span.end - span.start) if span.end > span.start else 0.0)
    span.close()
    total_ms, net_ms = 1e3 * float(np.median(totals)), 1e3 * float(np.median(nets))
    return {
        f"{name}_total_ms": total_ms,
        f"{name}_network_ms": net_ms,
        f"{name}_overhead_ms": max(0.0, total_ms - net_ms),
    }


def bench_neural_overhead(repeats: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    rgb = make_geometry_case(0, n_keyframes=1, image_size=(224, 224)).views[0].rgb

    def effnet() -> tuple[Any, Any]:
        from anyimagenav.backends.features.efficientnet import EfficientNetLite0Features

        backend = EfficientNetLite0Features(resolution=None)
        return backend, backend.model

    def dinov2() -> tuple[Any, Any]:
        import torch
        import transformers

        from anyimagenav.backends.features.dinov2 import DINOv2Features

        torch.manual_seed(0)
        cfg = transformers.Dinov2Config(
            patch_size=14,
            image_size=224,
            hidden_size=64,
            num_hidden_layers=2,
            num_attention_heads=2,
            intermediate_size=128,
        )
        model = transformers.Dinov2Model(cfg).eval()
        return DINOv2Features(model), model

    def clip() -> tuple[Any, Any]:
        import torch
        import transformers

        from anyimagenav.backends.features.clip import CLIPFeatures

        torch.manual_seed(0)
        cfg = transformers.CLIPVisionConfig(
            hidden_size=64,
            num_hidden_layers=2,
            num_attention_heads=2,
            intermediate_size=128,
            patch_size=16,
            image_size=224,
        )
        model = transformers.CLIPVisionModel(cfg).eval()
        return CLIPFeatures(model), model

    for name, build in (("efficientnet", effnet), ("dinov2_tiny", dinov2), ("clip_tiny", clip)):
        try:
            out.update(_adapter_overhead(name, build, lambda b: b.extract(rgb), repeats))
        except Exception as exc:  # a broken optional adapter must not hide the other numbers
            print(f"{name}: failed ({type(exc).__name__}: {exc})")

    def da3() -> tuple[Any, Any]:
        import torch
        from depth_anything_3.cfg import create_object, load_config
        from depth_anything_3.registry import MODEL_REGISTRY

        from anyimagenav.backends.geometry.da3 import DepthAnything3Geometry

        torch.manual_seed(0)
        net = create_object(load_config(MODEL_REGISTRY["da3-small"])).eval()
        return DepthAnything3Geometry(net), net

    case = make_geometry_case(0, n_keyframes=3, image_size=(154, 112))
    try:
        out.update(
            _adapter_overhead(
                "da3_small_4views", da3, lambda b: b.infer(list(case.views)), min(repeats, 3)
            )
        )
    except Exception as exc:
        print(f"da3: failed ({type(exc).__name__}: {exc})")
    for module, name in (("vggt", "vggt"), ("pi3", "pi3")):
        try:
            __import__(module)
        except ImportError:
            print(f"{name}: not installed (not on the package index), skipped")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=12, help="generated registration cases")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per case")
    parser.add_argument("--builtin-goals", type=int, default=10, help="goals in the built-in scene")
    parser.add_argument("--no-builtin", action="store_true", help="skip the built-in simulator")
    parser.add_argument("--no-neural", action="store_true", help="skip the neural adapters")
    args = parser.parse_args()

    results: dict[str, Any] = {}
    results.update(bench_weightfree(args.cases, args.repeats))
    print(json.dumps({k: round(v, 4) for k, v in results.items()}))
    if not args.no_builtin:
        builtin = bench_weightfree_builtin(args.builtin_goals)
        print(json.dumps({k: round(v, 4) for k, v in builtin.items()}))
        results.update(builtin)
    results.update(bench_handcrafted(args.repeats))
    if not args.no_neural:
        neural = bench_neural_overhead(args.repeats)
        print(json.dumps({k: round(v, 3) for k, v in neural.items()}))
        results.update(neural)
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in results.items()}))


if __name__ == "__main__":
    main()
