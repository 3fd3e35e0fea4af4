"""The common part of the benchmarks' small C drivers of FMI 2 FMUs (``dlopen`` of an FMU's
library, no Python in the timed loop): the preamble that looks up an FMU's set-up functions
and makes an instance ready to step, and the driver's compilation with gcc.

A driver's source is ``SETUP + <its own code>``; its own code calls ``setup_of(lib)`` once
per library and ``make(&setup, guid, name, &callbacks)`` per instance (or the set-up
functions one by one, to set parameters before the initialisation).
"""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from pathlib import Path

__all__ = ["SETUP", "compile_driver"]

SETUP = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2FunctionTypes.h"

/* The set-up functions of an FMU's library. */
typedef struct {
    fmi2InstantiateTYPE *inst;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *leave;
} Setup;

static Setup setup_of(void *lib) {
    Setup s;
    s.inst = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    s.setup = (fmi2SetupExperimentTYPE *)dlsym(lib, "fmi2SetupExperiment");
    s.enter = (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
    s.leave = (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
    return s;
}

/* A co-simulation instance ``name`` of the FMU ``guid`` set up at t = 0 (no tolerance, no
 * stop time) and initialised from its start values; NULL when a call fails. */
static fmi2Component make(const Setup *s, const char *guid, const char *name,
                          const fmi2CallbackFunctions *cb) {
    fmi2Component c = s->inst(name, fmi2CoSimulation, guid, "", cb, fmi2False, fmi2False);
    if (!c || s->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) || s->enter(c) || s->leave(c)) return NULL;
    return c;
}
"""


def compile_driver(source: str, src: Path, exe: Path, *, include: Path, flags: Sequence[str] = (),
                   libs: Sequence[str] = ("-ldl",)) -> Path:
    """Write ``source`` to ``src`` and compile it (``gcc -O2 <flags> -I<include>``, linked
    with ``libs``) into ``exe``; returns ``exe``.

    Raises:
        subprocess.CalledProcessError: when gcc fails.
    """
    src.write_text(source)
    subprocess.run(["gcc", "-O2", *flags, f"-I{include}", str(src), "-o", str(exe), *libs], check=True)
    return exe
