"""open3d imports on a Linux machine without libusb (issue 11): the libusb preload."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from anyimagenav import _optional
from anyimagenav.errors import MissingDependencyError


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the preload is Linux only")
def test_require_open3d_works_in_a_fresh_process() -> None:
    # On a machine without a system libusb (like CI's) this is the libusb-package path;
    # with one it is the system library. Either way the ray caster must construct.
    proc = _run(
        """
        import ctypes, sys
        from anyimagenav._optional import require
        o3d = require("open3d", extra="core", purpose="test")
        o3d.t.geometry.RaycastingScene()
        try:
            ctypes.CDLL("libusb-1.0.so.0", mode=getattr(ctypes, "RTLD_NOLOAD", 4))
            print("libusb-loaded")
        except OSError:
            print("libusb-not-loaded")
        """
    )
    assert proc.returncode == 0, proc.stderr
    assert "libusb-loaded" in proc.stdout


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the preload is Linux only")
def test_plain_open3d_import_fails_without_the_preload_when_the_system_lacks_libusb() -> None:
    # Documents why the preload exists: only meaningful where the system has no libusb.
    probe = _run('import ctypes; ctypes.CDLL("libusb-1.0.so.0")')
    if probe.returncode == 0:
        pytest.skip("this machine has a system libusb")
    proc = _run("import open3d")
    assert proc.returncode != 0
    assert "libusb-1.0.so.0" in proc.stderr


def test_preload_does_nothing_off_linux(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    monkeypatch.setattr(_optional, "_libusb_checked", False)
    monkeypatch.setattr(_optional.sys, "platform", "darwin")
    monkeypatch.setattr(_optional.ctypes, "CDLL", lambda *a, **k: calls.append(str(a[0])))
    _optional._preload_libusb()
    assert calls == []


def test_preload_prefers_the_system_library(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[str, int]] = []
    monkeypatch.setattr(_optional, "_libusb_checked", False)
    monkeypatch.setattr(_optional.sys, "platform", "linux")
    monkeypatch.delitem(sys.modules, "open3d", raising=False)

    def fake_cdll(name: str, mode: int = 0) -> None:
        calls.append((str(name), mode))

    monkeypatch.setattr(_optional.ctypes, "CDLL", fake_cdll)
    _optional._preload_libusb()
    assert calls == [("libusb-1.0.so.0", 0)]  # found on the system: the wheel is not loaded


def test_preload_loads_the_wheel_globally_when_the_system_lacks_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls: list[tuple[str, int]] = []
    monkeypatch.setattr(_optional, "_libusb_checked", False)
    monkeypatch.setattr(_optional.sys, "platform", "linux")
    monkeypatch.delitem(sys.modules, "open3d", raising=False)

    def fake_cdll(name: str, mode: int = 0) -> None:
        calls.append((str(name), mode))
        if name == "libusb-1.0.so.0":
            raise OSError("not found")

    class FakePackage:
        @staticmethod
        def get_library_path() -> str:
            return "/wheel/libusb-1.0.so"

    monkeypatch.setattr(_optional.ctypes, "CDLL", fake_cdll)
    monkeypatch.setitem(sys.modules, "libusb_package", FakePackage)
    _optional._preload_libusb()
    assert calls == [
        ("libusb-1.0.so.0", 0),
        ("/wheel/libusb-1.0.so", _optional.ctypes.RTLD_GLOBAL),
    ]


def test_missing_module_names_the_extra() -> None:
    with pytest.raises(MissingDependencyError, match=r"anyimagenav\[nosuchextra\]"):
        _optional.require("no_such_module_xyz", extra="nosuchextra", purpose="a test")
