"""Session-wide test setup.

open3d is a core dependency; on a Linux machine without libusb its import only works
after :func:`anyimagenav._optional.is_available` has preloaded the library from the
``libusb-package`` wheel, the way every library code path does through ``require``.
Test modules that ``pytest.importorskip("open3d")`` directly would otherwise be skipped
silently on such a machine (as CI's is), so the preload happens once here.
"""

from __future__ import annotations

from anyimagenav._optional import is_available

is_available("open3d")
