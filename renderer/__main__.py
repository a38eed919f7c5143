"""``python -m renderer``: the ``raster`` command line (see ``raster --help``)."""

import sys

from .cli import main

sys.exit(main())
