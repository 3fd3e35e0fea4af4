"""Test-suite settings shared by every test module."""

import atexit
import os
import shutil
import signal
import tempfile

# One BLAS thread: the suite's matrices are tiny, and on a loaded 2-core machine OpenBLAS
# thread contention made a 2x2 expm take ~10 ms instead of ~20 us.  Effective only when set
# before numpy loads, which is why .ci/run exports it too.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

# The FMU build cache of the whole suite: a private temporary folder (never the user's
# ~/.cache), shared by the tests of one session and inherited by their subprocesses.
_CACHE = tempfile.mkdtemp(prefix="niswarm-test-cache-")
os.environ["NISWARM_CACHE_DIR"] = _CACHE
os.environ.pop("NISWARM_NO_CACHE", None)
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)

# A suite started in the background of a non-interactive shell (`cmd &`, nohup) inherits
# SIGINT ignored, and an ignored disposition survives exec: the children the Ctrl-C tests
# start would then ignore the SIGINT they are sent and sit out their timeouts.  A Python
# handler here is reset to the default on exec, so every child starts as under a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
