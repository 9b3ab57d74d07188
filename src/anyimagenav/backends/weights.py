"""Safe loading of model weights from a local path.

One function, :func:`load_weights`, is the only way the neural adapters read
weights. It never downloads anything: a path is a local file or a local
directory. ``.safetensors`` is preferred (no code execution on load);
``.pt`` / ``.pth`` / ``.bin`` checkpoints load only through
``torch.load(weights_only=True)``, which refuses pickled code. A checkpoint
that needs full unpickling loads only when the caller opts in with
``allow_pickle=True`` (trusted files only).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from anyimagenav._optional import require
from anyimagenav.errors import BackendError, ConfigError

__all__ = ["SAFE_SUFFIXES", "TORCH_SUFFIXES", "load_weights", "resolve_weights_file", "sha256_of"]

SAFE_SUFFIXES: tuple[str, ...] = (".safetensors",)
"""File endings loaded with ``safetensors`` (preferred)."""
TORCH_SUFFIXES: tuple[str, ...] = (".pt", ".pth", ".bin", ".ckpt")
"""File endings loaded with ``torch.load(weights_only=True)``."""

# Keys under which training scripts commonly nest the state dict.
_NESTED_KEYS = ("state_dict", "model", "model_state_dict", "module")


def sha256_of(path: str | Path, *, chunk_bytes: int = 1 << 20) -> str:
    """Return the hex SHA-256 digest of a file, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk_bytes):
            digest.update(block)
    return digest.hexdigest()


def resolve_weights_file(path: str | Path) -> Path:
    """Return the weights file for ``path`` (a file, or a directory holding one).

    In a directory, ``model.safetensors`` wins, then a single ``*.safetensors``
    file, then a single torch checkpoint (``.pt`` / ``.pth`` / ``.bin`` / ``.ckpt``).

    Raises:
        ConfigError: The path does not exist, or a directory holds no (or
            several ambiguous) weight files.
    """
    p = Path(path).expanduser()
    if p.is_file():
        return p
    if not p.is_dir():
        raise ConfigError(
            f"weights path {str(p)!r} does not exist (weights are only read from local "
            "paths; nothing is downloaded)"
        )
    if (p / "model.safetensors").is_file():
        return p / "model.safetensors"
    for suffixes in (SAFE_SUFFIXES, TORCH_SUFFIXES):
        found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in suffixes)
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            raise ConfigError(
                f"weights directory {str(p)!r} holds several weight files "
                f"({', '.join(f.name for f in found)}); pass the file itself"
            )
    raise ConfigError(
        f"weights directory {str(p)!r} holds no weight file "
        f"(looked for {', '.join(SAFE_SUFFIXES + TORCH_SUFFIXES)})"
    )


def load_weights(
    path: str | Path,
    *,
    sha256: str | None = None,
    allow_pickle: bool = False,
    map_location: str = "cpu",
) -> dict[str, Any]:
    """Load a state dict (name -> tensor) from a local file or directory.

    Args:
        path: A ``.safetensors`` / ``.pt`` / ``.pth`` / ``.bin`` / ``.ckpt``
            file, or a directory holding one (see :func:`resolve_weights_file`).
        sha256: Expected hex SHA-256 of the file; the load is refused on a mismatch.
        allow_pickle: Permit a full (unsafe) unpickle when
            ``torch.load(weights_only=True)`` refuses the file. Only for files
            you trust: unpickling can run arbitrary code.
        map_location: Device the tensors are loaded onto.

    Returns:
        A dict of parameter name to ``torch.Tensor``. A checkpoint that nests
        its weights under ``"state_dict"`` / ``"model"`` is unwrapped.

    Raises:
        ConfigError: Missing path, unknown file type, or a SHA-256 mismatch.
        BackendError: The file is corrupt, or needs unpickling and
            ``allow_pickle`` is False (the message says how to opt in).
        MissingDependencyError: ``torch`` / ``safetensors`` are not installed.
    """
    file = resolve_weights_file(path)
    if sha256 is not None:
        want = sha256.strip().lower()
        got = sha256_of(file)
        if got != want:
            raise ConfigError(
                f"weights file {str(file)!r}: SHA-256 mismatch (expected {want}, got {got})"
            )
    suffix = file.suffix.lower()
    if suffix in SAFE_SUFFIXES:
        st = require("safetensors.torch", extra="torch", purpose="Loading .safetensors weights")
        try:
            tensors: dict[str, Any] = dict(st.load_file(str(file), device=map_location))
        except Exception as exc:  # safetensors raises its own error types
            raise BackendError(f"could not read safetensors file {str(file)!r}: {exc}") from exc
        return tensors
    if suffix not in TORCH_SUFFIXES:
        raise ConfigError(
            f"weights file {str(file)!r}: unknown type {suffix!r} "
            f"(expected one of {', '.join(SAFE_SUFFIXES + TORCH_SUFFIXES)})"
        )
    torch = require("torch", extra="torch", purpose="Loading torch checkpoints")
    try:
        obj = torch.load(str(file), map_location=map_location, weights_only=True)
    except Exception as exc:
        # weights_only=True raises UnpicklingError for files that carry code
        # objects; anything else (truncated file) also lands here.
        if not allow_pickle:
            raise BackendError(
                f"refused to load {str(file)!r}: it cannot be read with "
                f"torch.load(weights_only=True) ({type(exc).__name__}: {exc}). "
                "Convert it to .safetensors, or, only if you trust the file, pass "
                "allow_pickle=True (an unsafe unpickle that can run arbitrary code)."
            ) from exc
        try:
            obj = torch.load(str(file), map_location=map_location, weights_only=False)
        except Exception as exc2:
            raise BackendError(f"could not read checkpoint {str(file)!r}: {exc2}") from exc2
    return _as_state_dict(obj, file, torch)


def _as_state_dict(obj: object, file: Path, torch: Any) -> dict[str, Any]:
    """Unwrap a nested checkpoint down to its name -> tensor mapping."""
    for _ in range(3):
        if (
            isinstance(obj, Mapping)
            and obj
            and all(isinstance(v, torch.Tensor) for v in obj.values())
        ):
            return {str(k): v for k, v in obj.items()}
        if isinstance(obj, Mapping):
            inner = next((obj[k] for k in _NESTED_KEYS if k in obj), None)
            if inner is None:
                break
            obj = inner
        else:
            break
    raise BackendError(
        f"checkpoint {str(file)!r} holds no state dict of tensors (top level: {type(obj).__name__})"
    )
