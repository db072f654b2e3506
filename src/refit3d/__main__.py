"""``python -m refit3d`` runs the command line."""

import sys

from refit3d.cli import main

sys.exit(main())
