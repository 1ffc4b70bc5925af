"""``python -m fabricfit.cli``."""

import sys

from . import main

sys.exit(main())
