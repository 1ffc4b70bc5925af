"""``python -m fabricfit``: the command line (:func:`fabricfit.cli.main`)."""

import sys

from .cli import main

sys.exit(main())
