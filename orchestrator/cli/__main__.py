"""``python -m niswarm.orchestrator.cli`` = ``niswarm``."""

import sys

from ._entry import main

sys.exit(main())
