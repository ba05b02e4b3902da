"""``python -m fvsolver`` -> :func:`fvsolver.cli.main`."""

import sys

from .cli import main

sys.exit(main())
