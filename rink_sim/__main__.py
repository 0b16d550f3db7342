"""``python -m rink_sim`` → :func:`rink_sim.cli.main`."""

import sys

from rink_sim.cli import main

sys.exit(main())
