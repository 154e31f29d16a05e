"""``python -m console`` runs the ``cbpa`` command line."""

import sys

from console.cli import main

sys.exit(main())
