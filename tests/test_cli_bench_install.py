"""`anyimagenav bench` outside a source checkout says what it needs (issue 11)."""

from __future__ import annotations

from pathlib import Path

import pytest

from anyimagenav import cli
from anyimagenav.errors import ConfigError


def test_bench_dir_in_a_wheel_install_names_the_checkout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    site = tmp_path / "venv" / "lib" / "python3.11" / "site-packages" / "anyimagenav"
    site.mkdir(parents=True)
    (site / "cli").mkdir()
    monkeypatch.setattr(cli, "__file__", str(site / "cli" / "__init__.py"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    with pytest.raises(ConfigError) as info:
        cli._benchmarks_dir(None)
    msg = str(info.value)
    assert "source checkout" in msg and "--dir" in msg
    # Only the working directory is searched: no guess inside the virtual environment.
    assert str(work / "benchmarks") in msg
    assert "python3.11" not in msg


def test_bench_dir_prefers_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "bench_x.py").write_text("print('{}')\n")
    monkeypatch.chdir(tmp_path)
    assert cli._benchmarks_dir(None) == tmp_path / "benchmarks"


def test_bench_in_a_wheel_install_is_one_error_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(cli, "__file__", str(tmp_path / "site-packages" / "anyimagenav" / "cli.py"))
    monkeypatch.chdir(tmp_path)
    assert cli.main(["bench", "--list"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "source checkout" in err[0]
