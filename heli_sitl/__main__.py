"""``python -m heli_sitl``: the same as the ``heli-sitl`` command."""

import sys

from heli_sitl.cli import main

sys.exit(main())
