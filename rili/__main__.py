"""``python -m rili``: the same as the ``rili`` command."""

import sys

from rili.cli import main

sys.exit(main())
