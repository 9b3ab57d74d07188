"""``python -m anyimagenav.cli``: the ``anyimagenav`` command."""

import sys

from anyimagenav.cli import main

sys.exit(main())
