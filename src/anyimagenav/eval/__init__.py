"""Evaluation: run and score episodes, and the harness that runs many of them.

:func:`run_episode` runs any :class:`~anyimagenav.types.Agent` through one episode
and scores it; ``anyimagenav.eval.metrics`` holds the paper's metrics (Sec. 3.1).
The harness (:func:`evaluate`, executors, results files, summaries) is documented
in ``docs/evaluation.md``. Nothing here imports the reference agent or pictures.
"""

from anyimagenav.eval.episode import EpisodeResult, ExplainedAgent, failure_label, run_episode
from anyimagenav.eval.episode_io import load_episode_file
from anyimagenav.eval.episode_set import EpisodeSet
from anyimagenav.eval.executors import ProcessExecutor, RayExecutor, SerialExecutor, make_executor
from anyimagenav.eval.harness import evaluate
from anyimagenav.eval.metrics import heading_error_deg, position_error_m, spl, success
from anyimagenav.eval.records import FAILURE_LABELS, EvalError, read_results
from anyimagenav.eval.seeds import episode_seed
from anyimagenav.eval.summary import summarize

__all__ = [
    "FAILURE_LABELS",
    "EpisodeResult",
    "EpisodeSet",
    "EvalError",
    "ExplainedAgent",
    "ProcessExecutor",
    "RayExecutor",
    "SerialExecutor",
    "episode_seed",
    "evaluate",
    "failure_label",
    "heading_error_deg",
    "load_episode_file",
    "make_executor",
    "position_error_m",
    "read_results",
    "run_episode",
    "spl",
    "success",
    "summarize",
]
