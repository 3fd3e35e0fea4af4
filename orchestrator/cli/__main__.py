"""``python -m niswarm.orchestrator.cli`` = ``niswarm``."""

import sys

from ._main import main

sys.exit(main())
