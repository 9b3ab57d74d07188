"""A cheap, deterministic stand-in episode runner for testing the harness.

It plays no episode: its metrics are drawn from the per-episode seed, so any
executor, worker count or order must reproduce them exactly. Use it to check a
cluster setup or a results pipeline in seconds::

    anyimagenav eval --episodes eps.json --out out \\
        --runner anyimagenav.eval.synthetic:SyntheticRunner

Behaviour is set under ``config["synthetic"]``:

- ``fail_ids``: episode ids that raise (to exercise ``status="error"``),
- ``sleep_s``: seconds to sleep per episode (to exercise kills and resume),
- ``busy_iters``: a fixed amount of pure-Python CPU work per episode (throughput),
- ``crash_once_at`` and ``crash_marker``: the first time episode ``crash_once_at``
  starts, create the file ``crash_marker`` and raise ``SystemExit`` (a crash
  half-way, once: a resumed run with the same config goes through).
- ``hang_ids``: episode ids that never return (to exercise the per-episode limit),
- ``segfault_ids``: episode ids whose process dies of ``SIGSEGV`` (to exercise a
  dying worker; never use it with the serial executor),
- ``run_log``: a file to which each episode appends its id when it starts (to count
  how often an episode was run).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from anyimagenav.eval.records import FAILURE_LABELS

__all__ = ["SyntheticRunner"]


class SyntheticRunner:
    """``runner(episode, config, seed) -> result`` with seeded fake metrics."""

    def __init__(self) -> None:
        self.episodes_run = 0

    def __call__(
        self, episode: Mapping[str, Any], config: Mapping[str, Any], seed: int
    ) -> dict[str, Any]:
        opts: Mapping[str, Any] = config.get("synthetic", {}) or {}
        episode_id = str(episode["episode_id"])
        if opts.get("run_log"):
            with open(str(opts["run_log"]), "a", encoding="utf-8") as fh:
                fh.write(episode_id + "\n")
        if episode_id in set(map(str, opts.get("segfault_ids", ()))):
            os.kill(os.getpid(), signal.SIGSEGV)
        if episode_id in set(map(str, opts.get("hang_ids", ()))):
            while True:
                time.sleep(3600.0)
        crash_at = opts.get("crash_once_at")
        if crash_at is not None and str(crash_at) == episode_id:
            marker = Path(str(opts["crash_marker"]))
            if not marker.exists():
                marker.touch()
                raise SystemExit(f"synthetic runner: crash at episode {episode_id}")
        self.episodes_run += 1
        if episode_id in set(map(str, opts.get("fail_ids", ()))):
            raise RuntimeError(f"synthetic failure in episode {episode_id}")
        if float(opts.get("sleep_s", 0.0)) > 0:
            time.sleep(float(opts["sleep_s"]))
        acc = 0
        for i in range(int(opts.get("busy_iters", 0))):
            acc = (acc * 31 + i) % 1000003
        rng = np.random.default_rng(seed)
        geodesic = float(episode.get("geodesic_distance_m", 2.0 + 6.0 * rng.random()))
        eps_pos = float(rng.gamma(1.5, 0.15))
        eps_head = float(min(180.0, rng.gamma(1.2, 2.0)))
        success = eps_pos <= 1.0 and rng.random() < 0.9
        path = geodesic * float(1.0 + rng.gamma(2.0, 0.3))
        spl = geodesic / max(geodesic, path) if success else 0.0
        failure = None if success else FAILURE_LABELS[int(rng.integers(len(FAILURE_LABELS)))]
        return {
            "metrics": {
                "success": float(success),
                "spl": spl,
                "eps_pos_m": eps_pos,
                "eps_head_deg": eps_head,
                "geodesic_distance_m": geodesic,
                "path_length_m": path,
            },
            "failure": failure,
            "geometry_calls": int(rng.integers(0, 12)),
            "steps": int(rng.integers(20, 500)),
            "extra": {"busy": acc},
        }
