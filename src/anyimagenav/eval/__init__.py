"""Evaluation: episode metrics (and, in sibling modules, episodes, runners, reports).

``anyimagenav.eval.metrics`` holds the paper's metrics (Sec. 3.1). The harness
(:func:`evaluate`, executors, results files, summaries) is documented in
``docs/evaluation.md``.
"""

from anyimagenav.eval.episode_io import EpisodeSet, load_episode_file
from anyimagenav.eval.executors import ProcessExecutor, RayExecutor, SerialExecutor, make_executor
from anyimagenav.eval.harness import evaluate
from anyimagenav.eval.metrics import heading_error_deg, position_error_m, spl, success
from anyimagenav.eval.records import FAILURE_LABELS, EvalError, read_results
from anyimagenav.eval.seeds import episode_seed
from anyimagenav.eval.summary import summarize

__all__ = [
    "FAILURE_LABELS",
    "EpisodeSet",
    "EvalError",
    "ProcessExecutor",
    "RayExecutor",
    "SerialExecutor",
    "episode_seed",
    "evaluate",
    "heading_error_deg",
    "load_episode_file",
    "make_executor",
    "position_error_m",
    "read_results",
    "spl",
    "success",
    "summarize",
]
