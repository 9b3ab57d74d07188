"""The single door to heavy optional imports (torch, open3d, model packages).

``import anyimagenav`` must import none of them; a component that needs one
calls :func:`require` at construction or first use, which raises
:class:`~anyimagenav.errors.MissingDependencyError` naming the pip extra.
"""

from __future__ import annotations

import ctypes
import importlib
import sys
from types import ModuleType

from anyimagenav.errors import MissingDependencyError

__all__ = ["is_available", "require"]

# What to type to get a module when its extra alone is not the whole story.
_INSTALL_HINTS: dict[str, str] = {
    # Core dependencies: a broken install, not a missing extra.
    "cv2": "pip install 'opencv-python-headless<5'",
    "open3d": "pip install open3d (a slim Linux container also needs libGL, libEGL and "
    "libX11: apt-get install libegl1 libgl1 libx11-6; libusb comes from the "
    "'libusb-package' wheel)",
    "skfmm": "pip install scikit-fmm (needs a C++ compiler)",
    "scipy": "pip install scipy",
    "threadpoolctl": "pip install threadpoolctl",
    "habitat_sim": "conda install habitat-sim -c conda-forge -c aihabitat (no wheel on PyPI)",
    "quaternion": "pip install numpy-quaternion",
    "vggt": "pip install 'vggt @ git+https://github.com/facebookresearch/vggt' "
    "(not on the package index)",
    "pi3": "pip install 'git+https://github.com/yyfz/Pi3' (not on the package index)",
    "depth_anything_3": "pip install --no-deps depth-anything-3 && pip install 'anyimagenav[da3]'",
}


def require(module: str, *, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise an error saying how to install it.

    Args:
        module: Dotted module name, e.g. ``"torch"`` or ``"open3d"``.
        extra: The anyimagenav pip extra that installs it, e.g. ``"dinov2"``; ``"core"``
            for the core dependencies (a broken install rather than a missing extra).
        purpose: What the caller needs it for, shown in the message.

    Returns:
        The imported module.

    Raises:
        MissingDependencyError: If the module cannot be imported. The original
            ``ImportError`` is chained as ``__cause__``.
    """
    top = module.split(".")[0]
    if top == "open3d":
        _preload_libusb()
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        default = (
            "pip install anyimagenav" if extra == "core" else f"pip install 'anyimagenav[{extra}]'"
        )
        hint = _INSTALL_HINTS.get(top, default)
        raise MissingDependencyError(
            f"{purpose} needs the optional package '{top}', which could not be imported "
            f"({exc}). Install it with: {hint}"
        ) from exc


_LIBUSB_SONAME = "libusb-1.0.so.0"
_libusb_checked = False


def _preload_libusb() -> None:
    """Satisfy open3d's link to ``libusb-1.0.so.0`` on Linux machines that lack it.

    open3d's Linux wheel links libusb (for its RealSense support) even when nothing
    uses it, so ``import open3d`` fails on a slim container without it. The
    ``libusb-package`` wheel (a core dependency on Linux) ships that library;
    loading it with ``RTLD_GLOBAL`` before the first ``import open3d`` lets the
    dynamic loader resolve the soname. Does nothing off Linux, when open3d is
    already imported, when the system has libusb, or when the wheel is missing
    (the import then fails with the usual message).
    """
    global _libusb_checked
    if _libusb_checked or not sys.platform.startswith("linux") or "open3d" in sys.modules:
        return
    _libusb_checked = True
    try:
        ctypes.CDLL(_LIBUSB_SONAME)
        return  # the system has it
    except OSError:
        pass
    try:
        import libusb_package

        path = libusb_package.get_library_path()
    except Exception:
        return
    if path is None:
        return
    try:
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    except OSError:
        return


def is_available(module: str) -> bool:
    """Return whether ``module`` can be imported, without raising."""
    if module.split(".")[0] == "open3d":
        _preload_libusb()
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True
