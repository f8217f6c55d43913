"""``python -m stack`` is ``python -m stack.router`` until the demo runner arrives."""

import sys

from stack.router import main

sys.exit(main())
