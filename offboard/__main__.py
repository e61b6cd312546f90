"""``python -m offboard``: the vehicle-only CLI."""

import sys

from offboard.cli import main

sys.exit(main())
