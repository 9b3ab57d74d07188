"""The mapping, exploration and planning packages import no heavy dependency."""

from __future__ import annotations

import subprocess
import sys


def test_no_heavy_imports() -> None:
    code = (
        "import sys\n"
        "import anyimagenav.mapping, anyimagenav.exploration, anyimagenav.planning\n"
        "bad = [m for m in ('torch', 'open3d', 'cv2', 'skfmm', 'matplotlib', 'scipy.ndimage')"
        " if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-W", "error", "-c", code], check=True)
