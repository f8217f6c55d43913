"""``python -m stack`` runs the demo (``python -m stack.demo``); the router is ``python -m stack.router``."""

import sys

from stack.demo import main

sys.exit(main())
