"""Read an episode file into the harness's light episode records.

``anyimagenav eval --episodes FILE`` accepts:

- an anyimagenav episode set (``anyimagenav episodes`` writes one; the sim's
  versioned JSON(.gz) format, with its task settings),
- a habitat-lab episode file (PointNav-v1 / ImageNav ``{"episodes": [...]}``,
  Mezghani's bare list, InstanceImageNav-v1), with ``--scene-dir`` mapping each
  ``scene_id`` to a local mesh,
- a plain list of records for a custom runner: ``{"episodes": [{"episode_id": ...,
  ...}, ...]}`` or a bare list; the records are passed to the runner unchanged.

Each record is a JSON-able dict with ``episode_id`` and, where known, ``task``,
``difficulty``, ``scene_id`` and ``geodesic_distance_m`` (copied into results).
"""

from __future__ import annotations

import os
from typing import Any

from anyimagenav.errors import AnyImageNavError, ConfigError
from anyimagenav.eval.episode_set import EpisodeSet, read_json_file
from anyimagenav.eval.sim_episodes import load_anyimagenav_set, load_habitat_set

__all__ = ["load_episode_file"]


def _is_anyimagenav(data: Any) -> bool:
    return isinstance(data, dict) and str(data.get("format", "")).startswith("anyimagenav")


def _is_habitat(data: Any) -> bool:
    eps = data.get("episodes") if isinstance(data, dict) else data
    return (
        isinstance(eps, list)
        and bool(eps)
        and isinstance(eps[0], dict)
        and "start_position" in eps[0]
    )


def load_episode_file(
    path: str | os.PathLike[str], *, scene_dir: str | os.PathLike[str] | None = None
) -> EpisodeSet:
    """Load episodes from ``path`` (see the module docstring for the formats).

    Args:
        path: The episode file.
        scene_dir: Directory holding habitat-lab scenes' meshes (for habitat files).

    Raises:
        ConfigError: The file is missing, malformed, empty, or its episodes lack ids;
            errors from the simulator's readers are re-raised as one line naming the file.
    """
    data = read_json_file(path)
    if _is_anyimagenav(data) or _is_habitat(data):
        try:
            if _is_anyimagenav(data):
                return load_anyimagenav_set(path)
            return load_habitat_set(path, scene_dir=scene_dir)
        except ConfigError:
            raise
        except (AnyImageNavError, KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"malformed episode file {str(path)!r}: {exc}") from exc
    eps = data.get("episodes") if isinstance(data, dict) else data
    if not isinstance(eps, list):
        raise ConfigError(
            f"malformed episode file {str(path)!r}: expected a list of episodes or an "
            "object with an 'episodes' list"
        )
    if not eps:
        raise ConfigError(f"episode file {str(path)!r} holds no episodes")
    records: list[dict[str, Any]] = []
    for i, ep in enumerate(eps):
        if not isinstance(ep, dict) or "episode_id" not in ep:
            raise ConfigError(
                f"malformed episode file {str(path)!r}: episode {i} has no 'episode_id'"
            )
        records.append({**ep, "episode_id": str(ep["episode_id"])})
    settings = data.get("settings", {}) if isinstance(data, dict) else {}
    return EpisodeSet(records=records, settings=dict(settings or {}), source_format="records")
