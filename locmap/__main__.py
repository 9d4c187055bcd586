"""``python -m locmap``: the ``locmap`` command."""

import sys

from locmap.cli import main

sys.exit(main())
