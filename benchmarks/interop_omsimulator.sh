#!/usr/bin/env bash
# Build OMSimulator from source in a scratch folder (outside the repository), then run a
# niswarm export in it and compare with niswarm's own schedules.  Not used by CI.
#
#   benchmarks/interop_omsimulator.sh [SCRATCH]          # default /tmp/niswarm-omsimulator
#
# Environment:
#   OMS_REPO, OMS_3RDPARTY  git URLs or local mirrors of OpenModelica/OMSimulator and
#                           OpenModelica/OMSimulator-3rdParty (default: GitHub)
#   OMS_COMMIT, OMS_3RDPARTY_COMMIT  the pair known to build (b3cd458 / 1168b8e)
#   PYTHON                  the Python with niswarm installed (default: python)
#   JOBS                    parallel build jobs (default 2); the build runs under nice
#
# About 15 minutes on 2 idle cores.  The build is skipped when SCRATCH/install already
# holds OMSimulator's Python package.
set -euo pipefail

SCRATCH=$(realpath -m "${1:-/tmp/niswarm-omsimulator}")
OMS_REPO=${OMS_REPO:-https://github.com/OpenModelica/OMSimulator.git}
OMS_3RDPARTY=${OMS_3RDPARTY:-https://github.com/OpenModelica/OMSimulator-3rdParty.git}
OMS_COMMIT=${OMS_COMMIT:-b3cd458}
OMS_3RDPARTY_COMMIT=${OMS_3RDPARTY_COMMIT:-1168b8e}
PYTHON=${PYTHON:-python}
JOBS=${JOBS:-2}
HERE=$(cd "$(dirname "$0")" && pwd)

mkdir -p "$SCRATCH"
cd "$SCRATCH"
if ! find install -name capi.py -path '*OMSimulator*' 2>/dev/null | grep -q .; then
    [ -d src/.git ] || git clone -q --no-checkout "$OMS_REPO" src
    # a partial mirror may lack some large testsuite files; the build does not need them
    git -C src checkout -q "$OMS_COMMIT" || echo "warning: some files of $OMS_COMMIT are missing"
    if [ ! -d src/3rdParty/.git ]; then
        rm -rf src/3rdParty
        git clone -q --no-checkout "$OMS_3RDPARTY" src/3rdParty
    fi
    git -C src/3rdParty checkout -q "$OMS_3RDPARTY_COMMIT"
    nice -n 19 cmake -G Ninja -S src -B build -DCMAKE_BUILD_TYPE=Release \
        -DCMAKE_INSTALL_PREFIX="$SCRATCH/install" > cmake-configure.log 2>&1
    nice -n 19 cmake --build build --target install -j "$JOBS" > cmake-build.log 2>&1
fi
CAPI=$(find install -name capi.py -path '*OMSimulator*' | head -1)
OMS_PYTHONPATH=$(dirname "$(dirname "$CAPI")")
echo "OMSimulator Python package: $OMS_PYTHONPATH/OMSimulator"

PYTHONPATH="$OMS_PYTHONPATH${PYTHONPATH:+:$PYTHONPATH}" "$PYTHON" "$HERE/interop_omsimulator.py" \
    --work "$SCRATCH/run"
