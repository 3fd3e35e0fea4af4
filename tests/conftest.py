"""Test-suite settings shared by every test module."""

import atexit
import os
import shutil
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
