"""A third-party FMI 3.0 Co-Simulation plant with array variables, compiled here from C.

The double integrator of ``tests/hostile_fmus.py`` (the same exact zero-order-hold update,
the same IEEE operations), with FMI 3.0 arrays instead of scalars:

* ``start`` Float64[6], parameter: initial position (0..2) and velocity (3..5);
* ``accel`` Float64[3], input: the commanded acceleration;
* ``position`` Float64[3], output;
* ``state`` Float64[2][3], output: position (row 0) and velocity (row 1);
* ``gain`` Float64 (scalar) parameter, multiplies the command (1: none);
* the C function ``arrayplant_calls`` counts the process's get and set calls.

A scenario maps niswarm's ports to elements or slices of them (:data:`ARRAY_PORTS`).
"""

from __future__ import annotations

import os
import shlex
import subprocess
import zipfile
from pathlib import Path

from niswarm.fmus import fmi_header_dir

__all__ = ["ARRAY_PORTS", "build_array_plant"]

_TOKEN = "{a77a0000-0000-4000-8000-00000000a77a}"

#: the vector shorthand for init_pos / init_vel / pos, single elements for a_cmd
ARRAY_PORTS = ('{ "init_pos" = "start[0:3]", "init_vel" = "start[3:6]", "pos" = "position", '
               '"a_cmd.x" = "accel[0]", "a_cmd.y" = "accel[1]", "a_cmd.z" = "accel[2]" }')

_C = r"""
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

/* value references: 1 start[6], 2 accel[3], 3 position[3], 4 state[2][3], 5 gain, 0 time */
typedef struct { double start[6], accel[3], pos[3], vel[3], gain, t; } Inst;

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res,
    fmi3Boolean vis, fmi3Boolean log, fmi3Boolean ev, fmi3Boolean early,
    const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback logger, fmi3IntermediateUpdateCallback upd) {
    if (strcmp(token, "TOKEN") != 0) return NULL;
    Inst *s = calloc(1, sizeof(Inst));
    if (s) s->gain = 1.0;
    return s;
}
void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tol, fmi3Float64 tv,
                                       fmi3Float64 t0, fmi3Boolean stop, fmi3Float64 t1) {
    ((Inst *)c)->t = t0;
    return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Inst *s = c;
    for (int k = 0; k < 3; ++k) { s->pos[k] = s->start[k]; s->vel[k] = s->start[3 + k]; }
    return fmi3OK;
}
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }

/* how many fmi3GetFloat64 / fmi3SetFloat64 calls the process made (the tests of the call shim) */
static unsigned long gets, sets;
void arrayplant_calls(unsigned long *get, unsigned long *set) { *get = gets; *set = sets; }

static size_t size_of(fmi3ValueReference vr) {
    switch (vr) { case 0: return 1; case 1: return 6; case 2: return 3; case 3: return 3;
                  case 4: return 6; case 5: return 1; default: return 0; }
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 v[], size_t nv) {
    Inst *s = c;
    size_t at = 0;
    ++gets;
    for (size_t i = 0; i < nvr; ++i) {
        size_t n = size_of(vr[i]);
        if (n == 0 || at + n > nv) return fmi3Error;
        const double *src = vr[i] == 0 ? &s->t : vr[i] == 1 ? s->start : vr[i] == 2 ? s->accel
                          : vr[i] == 3 ? s->pos : vr[i] == 5 ? &s->gain : NULL;
        if (vr[i] == 4) { memcpy(v + at, s->pos, 3 * sizeof(double)); memcpy(v + at + 3, s->vel, 3 * sizeof(double)); }
        else memcpy(v + at, src, n * sizeof(double));
        at += n;
    }
    return at == nv ? fmi3OK : fmi3Error;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 v[], size_t nv) {
    Inst *s = c;
    size_t at = 0;
    ++sets;
    for (size_t i = 0; i < nvr; ++i) {
        double *dst = vr[i] == 1 ? s->start : vr[i] == 2 ? s->accel : vr[i] == 5 ? &s->gain : NULL;
        size_t n = size_of(vr[i]);
        if (dst == NULL || at + n > nv) return fmi3Error;
        memcpy(dst, v + at, n * sizeof(double));
        at += n;
    }
    return at == nv ? fmi3OK : fmi3Error;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
                      fmi3Boolean *ev, fmi3Boolean *term, fmi3Boolean *early, fmi3Float64 *last) {
    Inst *s = c;
    for (int k = 0; k < 3; ++k) {
        double a = s->gain * s->accel[k];
        s->pos[k] += s->vel[k] * h + 0.5 * a * h * h;
        s->vel[k] += a * h;
    }
    s->t = t + h;
    *ev = fmi3False; *term = fmi3False; *early = fmi3False; *last = t + h;
    return fmi3OK;
}
""".replace('"TOKEN"', f'"{_TOKEN}"')

_MD = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="arrayplant" instantiationToken="{_TOKEN}"
  description="double integrator with FMI 3.0 array variables (niswarm tests)">
  <CoSimulation modelIdentifier="arrayplant" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="start" valueReference="1" causality="parameter" variability="fixed" start="0 0 0 0 0 0">
      <Dimension start="6"/>
    </Float64>
    <Float64 name="accel" valueReference="2" causality="input" start="0 0 0">
      <Dimension start="3"/>
    </Float64>
    <Float64 name="position" valueReference="3" causality="output">
      <Dimension start="3"/>
    </Float64>
    <Float64 name="state" valueReference="4" causality="output">
      <Dimension start="2"/>
      <Dimension start="3"/>
    </Float64>
    <Float64 name="gain" valueReference="5" causality="parameter" variability="fixed" start="1"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3" dependencies=""/>
    <Output valueReference="4" dependencies=""/>
    <InitialUnknown valueReference="3" dependencies="1"/>
    <InitialUnknown valueReference="4" dependencies="1"/>
  </ModelStructure>
</fmiModelDescription>
"""


def build_array_plant(dest: Path) -> Path:
    """Compile and package ``dest/arrayplant.fmu`` (FMI 3.0 CS); returns its path."""
    dest.mkdir(parents=True, exist_ok=True)
    src = dest / "arrayplant.c"
    src.write_text(_C)
    lib = dest / "arrayplant.so"
    cc = shlex.split(os.environ.get("CC", "gcc"))
    subprocess.run([*cc, "-shared", "-fPIC", "-O1", f"-I{fmi_header_dir()}", str(src), "-o", str(lib)],
                   check=True, capture_output=True)
    fmu = dest / "arrayplant.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", _MD)
        zf.write(lib, "binaries/x86_64-linux/arrayplant.so")  # the platform niswarm builds for
    return fmu
