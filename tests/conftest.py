"""Session-wide test setup.

- open3d is a core dependency; on a Linux machine without libusb its import only works
  after :func:`anyimagenav._optional.is_available` has preloaded the library from the
  ``libusb-package`` wheel, the way every library code path does through ``require``.
  Test modules that ``pytest.importorskip("open3d")`` directly would otherwise be
  skipped silently on such a machine (as CI's is), so the preload happens once here.
- No test writes into the user's own cache directory.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from anyimagenav._optional import is_available

is_available("open3d")


@pytest.fixture(scope="session", autouse=True)
def _private_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    # load_scene caches under $ANYIMAGENAV_CACHE_DIR (else ~/.cache/anyimagenav):
    # point it at a temporary folder for the whole session, subprocesses included.
    old = os.environ.get("ANYIMAGENAV_CACHE_DIR")
    os.environ["ANYIMAGENAV_CACHE_DIR"] = str(tmp_path_factory.mktemp("anyimagenav-cache"))
    yield
    if old is None:
        os.environ.pop("ANYIMAGENAV_CACHE_DIR", None)
    else:
        os.environ["ANYIMAGENAV_CACHE_DIR"] = old
