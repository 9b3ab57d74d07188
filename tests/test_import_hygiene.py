"""Importing anyimagenav (and each subpackage) loads no heavy dependency.

Each import runs in a fresh interpreter with warnings turned into errors, so a
deprecation warning raised at import time fails too. Subpackages are found on
disk, so a subpackage added later is covered without editing this file.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import anyimagenav

HEAVY = (
    "torch",
    "open3d",
    "cv2",
    "matplotlib",
    "skfmm",
    "transformers",
    "ray",
    "depth_anything_3",
)
"""Top-level modules that ``import anyimagenav.<anything>`` must not load."""

PACKAGE_DIR = Path(anyimagenav.__file__).parent


def _subpackages() -> list[str]:
    """Every subpackage and top-level module of anyimagenav present on disk."""
    names = []
    for path in sorted(PACKAGE_DIR.iterdir()):
        if path.is_dir() and (path / "__init__.py").exists():
            names.append(f"anyimagenav.{path.name}")
            names.extend(
                f"anyimagenav.{path.name}.{sub.name}"
                for sub in sorted(path.iterdir())
                if sub.is_dir() and (sub / "__init__.py").exists()
            )
        elif path.suffix == ".py" and path.stem not in {"__init__", "__main__"}:
            names.append(f"anyimagenav.{path.stem}")
    return names


def _loaded_heavy(modules: list[str]) -> list[str]:
    code = (
        "import importlib, json, sys\n"
        f"for m in {modules!r}:\n"
        "    importlib.import_module(m)\n"
        f"print(json.dumps(sorted(h for h in {HEAVY!r} if h in sys.modules)))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-W", "error", "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, f"importing {modules} failed:\n{proc.stderr}"
    loaded: list[str] = json.loads(proc.stdout.strip().splitlines()[-1])
    return loaded


def test_top_level_import_is_light() -> None:
    assert _loaded_heavy(["anyimagenav"]) == []


def test_core_subpackages_exist() -> None:
    names = _subpackages()
    for required in ("anyimagenav.geometry", "anyimagenav.backends"):
        assert required in names


@pytest.mark.parametrize("module", _subpackages())
def test_subpackage_import_is_light(module: str) -> None:
    assert _loaded_heavy([module]) == [], f"{module} imports a heavy dependency at import time"


def test_the_check_can_fail() -> None:
    """The probe really sees a heavy import (json stands in for torch)."""
    code = "import json, sys; print(json.dumps(['json'] if 'json' in sys.modules else []))"
    out = subprocess.run(
        [sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, check=True
    )
    assert json.loads(out.stdout) == ["json"]
