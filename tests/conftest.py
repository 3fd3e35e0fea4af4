"""Test-suite settings shared by every test module."""

import os

# One BLAS thread: the suite's matrices are tiny, and on a loaded 2-core machine OpenBLAS
# thread contention made a 2x2 expm take ~10 ms instead of ~20 us.  Effective only when set
# before numpy loads, which is why .ci/run exports it too.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
