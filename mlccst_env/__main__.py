"""``python -m mlccst_env`` runs the ``mlccst`` command line."""

import sys

from .cli import main

sys.exit(main())
