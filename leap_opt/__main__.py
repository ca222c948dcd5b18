"""``python -m leap_opt``: the ``leap-opt`` command."""

import sys

from .cli import main

sys.exit(main())
