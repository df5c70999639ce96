"""Entry point: ``python -m dcspose_train``."""

import sys

from .cli import main

sys.exit(main())
