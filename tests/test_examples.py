"""Every script in examples/ runs with a small setting and writes what it promises.

Scripts are discovered with a glob, so a new example is tested as soon as it exists. A
known script runs with the options agreed in its argparse (``--quick`` and friends) and
must write the files listed below. A script not listed here yet is run with ``--quick``
and ``--out`` if its ``--help`` offers them, and must exit 0 (and write something in its
output folder). A script without ``--out`` gets its output folder as the first positional
argument. Outputs go to a temporary folder, not to the repository's ``out/``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("[0-9][0-9]_*.py"))
TIMEOUT_S = 240


@dataclass(frozen=True)
class Case:
    args: tuple[str, ...] = ()
    """Options for a small, fast run (the output folder is added as --out)."""
    outputs: tuple[str, ...] = ()
    """Files the script promises under its output folder."""
    slow: bool = False
    """Takes more than a few seconds on a busy 2-core machine."""
    env: dict[str, str] = field(default_factory=dict)


KNOWN: dict[str, Case] = {
    "01_align_reconstruction.py": Case(outputs=("alignment.json",)),
    "02_plan_on_occupancy_grid.py": Case(outputs=("paths.png",)),
    "03_relevance_map_from_frames.py": Case(
        args=("--quick",), outputs=("recording.npz", "relevance_bev.png")
    ),
    "04_custom_agent.py": Case(
        args=("--quick", "--rules", "nearest,paper"), outputs=("metrics.json",), slow=True
    ),
    "05_swap_backends.py": Case(
        args=("--quick",), outputs=("comparison.md", "comparison.json"), slow=True
    ),
    "06_bring_your_own_backend.py": Case(args=("--quick",), outputs=("result.json",), slow=True),
    "07_real_mesh.py": Case(
        args=("--quick",),
        outputs=("generated_scene.glb", "episodes.json", "results.json"),
        slow=True,
    ),
    "08_robot_loop.py": Case(
        outputs=("trace.jsonl", "summary.json", "goal_vs_final.png"), slow=True
    ),
    "09_ray_eval.py": Case(
        args=("--episodes", "2", "--workers", "2"),
        outputs=(
            "episodes.json.gz",
            "ray/results.jsonl",
            "ray/summary.json",
            "serial/results.jsonl",
            "serial/summary.json",
        ),
        slow=True,
    ),
}


def _env(extra: dict[str, str]) -> dict[str, str]:
    env = dict(os.environ)
    # Two busy cores: one thread per library keeps the scripts from fighting each other.
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(name, "1")
    env.update(extra)
    return env


def _run(
    script: Path, args: list[str], env: dict[str, str], cwd: Path
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(script), *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=TIMEOUT_S,
    )


def _params() -> list[object]:
    params: list[object] = []
    for script in EXAMPLES:
        case = KNOWN.get(script.name)
        marks = [pytest.mark.slow] if case is None or case.slow else []
        params.append(pytest.param(script, case, id=script.name, marks=marks))
    return params


@pytest.mark.parametrize(("script", "case"), _params())
def test_example_runs(script: Path, case: Case | None, tmp_path: Path) -> None:
    out = tmp_path / "out"
    takes_out = '"--out"' in script.read_text(encoding="utf-8")
    where = ["--out", str(out)] if takes_out else [str(out)]
    if case is None:
        # Not listed yet: use what its argparse offers.
        helped = _run(script, ["--help"], _env({}), ROOT)
        assert helped.returncode == 0, f"{script.name} --help failed:\n{helped.stderr[-3000:]}"
        offered = set(re.findall(r"--[a-z][a-z0-9-]*", helped.stdout))
        case = Case(args=tuple(a for a in ("--quick",) if a in offered))
    args = [*case.args, *where]
    proc = _run(script, args, _env(case.env), ROOT)
    assert proc.returncode == 0, (
        f"{script.name} {' '.join(args)} exited {proc.returncode}\n"
        f"--- stdout\n{proc.stdout[-2000:]}\n--- stderr\n{proc.stderr[-4000:]}"
    )
    missing = [name for name in case.outputs if not (out / name).is_file()]
    assert not missing, f"{script.name} did not write {missing} under {out}"
    if not case.outputs:
        assert out.is_dir() and any(out.iterdir()), f"{script.name} wrote nothing in {out}"


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_is_documented(script: Path) -> None:
    """Each script opens with a docstring saying what it shows, how to run it, what it writes."""
    text = script.read_text(encoding="utf-8")
    assert text.startswith('"""'), f"{script.name} has no module docstring"
    doc = text[3 : text.index('"""', 3)]
    assert f"python examples/{script.name}" in doc, (
        f"{script.name}: the docstring should show how to run it (python examples/{script.name})"
    )
    default_out = re.search(r'default=Path\("(out/[^"]+)"\)', text)
    if "--out" in text:
        assert default_out, f"{script.name}: --out should default to a folder under out/"
