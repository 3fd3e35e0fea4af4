"""``python -m niswarm.orchestrator.master._launcher_main FD``: the launcher process's entry
(a module of its own, so that running it does not re-run ``_launcher``, which the package
has already imported)."""

import sys

from ._launcher import main

if __name__ == "__main__":
    main(int(sys.argv[1]))
