"""Each navigation module imports alone, below the agent (no agent/, eval/, sim/, viz/)."""

from __future__ import annotations

import subprocess
import sys

import pytest

MODULES = [
    "approach",
    "arrival",
    "cascade",
    "costmap",
    "events",
    "motion",
    "scan",
    "stuck",
    "target",
]


@pytest.mark.parametrize("name", MODULES)
def test_module_imports_alone_and_stays_below_the_agent(name: str) -> None:
    code = (
        "import sys, warnings\n"
        "warnings.simplefilter('error')\n"
        f"import anyimagenav.navigation.{name}\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[:2] in "
        "(['anyimagenav', 'agent'], ['anyimagenav', 'eval'], ['anyimagenav', 'sim'], ['anyimagenav', 'viz']))\n"
        "heavy = sorted(m for m in ('torch', 'open3d', 'cv2', 'matplotlib') if m in sys.modules)\n"
        "print(bad, heavy)\n"
        "sys.exit(1 if bad or heavy else 0)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
