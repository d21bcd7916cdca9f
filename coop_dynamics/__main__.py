"""``python -m coop_dynamics`` runs the command line."""

import sys

from coop_dynamics.cli.main import main

sys.exit(main())
