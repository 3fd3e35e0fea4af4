"""The firmware's filter built in double precision, outside this repository (ekf_lockstep.py).

Nothing of the firmware is in this file: at build time it copies, from a
bitcraze/crazyflie-firmware checkout (2a18fc29), the headers of the include folders its
Python bindings use (``bindings/setup.py``) and the sources the lockstep needs
(``kalman_core.c``, ``mm_distance.c``, ``mm_tdoa.c``, ``outlierFilterTdoa.c`` and the
CMSIS-DSP matrix, sine and cosine functions they call) into a scratch folder, rewriting
them on the way:

* the type ``float`` → ``double`` (CMSIS's ``float32_t`` is a ``typedef float``: it follows),
* the single-precision libm calls (``sqrtf``, ``powf``, ``fabsf``, ``asinf``, ``fminf``, …)
  → their double versions,
* float literals ``9.81f`` → ``9.81`` (a double constant, as ours),
* CMSIS's ``sinTable_f32`` (float literals of 10 digits) → a table of ``math.sin`` at the
  same 513 points in double (``arm_common_tables.c`` is not built),

and compiles them with a small C interface of our own (below: flat functions on one filter
object, every value a double) into ``libfirmware_ekf_<precision>.so``.  With
``precision="float"`` nothing is rewritten (the shipped float32 arithmetic, the sine table
as shipped): that build must reproduce the firmware's SWIG bindings bit for bit, which
checks the interface itself.
"""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

# bindings/setup.py's include folders (a subset suffices; all are copied, headers only)
_INCLUDE = ("src/modules/interface", "src/modules/interface/controller",
            "src/modules/interface/kalman_core", "src/modules/interface/outlierfilter",
            "src/hal/interface", "src/utils/interface/lighthouse", "src/utils/interface",
            "build/include/generated", "src/config", "src/drivers/interface",
            "src/platform/interface", "vendor/CMSIS/CMSIS/DSP/Include",
            "vendor/CMSIS/CMSIS/Core/Include")
_DSP = "vendor/CMSIS/CMSIS/DSP/Source/"
_SOURCES = ("src/modules/src/kalman_core/kalman_core.c", "src/modules/src/kalman_core/mm_distance.c",
            "src/modules/src/kalman_core/mm_tdoa.c",
            "src/modules/src/outlierfilter/outlierFilterTdoa.c",
            _DSP + "MatrixFunctions/arm_mat_mult_f32.c", _DSP + "MatrixFunctions/arm_mat_trans_f32.c",
            _DSP + "MatrixFunctions/arm_mat_scale_f32.c", _DSP + "FastMathFunctions/arm_sin_f32.c",
            _DSP + "FastMathFunctions/arm_cos_f32.c")
_TABLE_SOURCE = _DSP + "CommonTables/arm_common_tables.c"  # the float build only

_FLOAT = re.compile(r"\bfloat\b")
_LIBM = re.compile(r"\b(sqrt|fabs|pow|asin|acos|atan2|atan|sin|cos|tan|exp|log|fmin|fmax|floor|"
                   r"ceil|round)f\s*\(")
_LITERAL = re.compile(r"(?<![\w.])((?:\d+\.\d*|\.\d+|\d+\.?)(?:[eE][-+]?\d+)?)[fF]\b")

# Our interface (no firmware code): one filter object, flat double arguments.
_SHIM = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "kalman_core.h"
#include "mm_distance.h"
#include "mm_tdoa.h"
#include "outlierFilterTdoa.h"

typedef struct {
  kalmanCoreData_t data;
  kalmanCoreParams_t params;
  OutlierFilterTdoaState_t outlier;
} Ekf;

void assertFail(char *exp, char *file, int line) {
  fprintf(stderr, "firmware assertion %s failed at %s:%d\n", exp, file, line);
  abort();
}

void *ekf_new(unsigned int now_ms) {
  Ekf *e = calloc(1, sizeof(Ekf));
  kalmanCoreDefaultParams(&e->params);
  outlierFilterTdoaReset(&e->outlier);
  kalmanCoreInit(&e->data, &e->params, now_ms);
  return e;
}
void ekf_free(void *e) { free(e); }
void ekf_distance(void *p, const double *anchor, double distance, double std) {
  Ekf *e = p;
  distanceMeasurement_t d;
  memset(&d, 0, sizeof d);
  d.x = anchor[0]; d.y = anchor[1]; d.z = anchor[2];
  d.distance = distance; d.stdDev = std;
  kalmanCoreUpdateWithDistance(&e->data, &d);
}
void ekf_tdoa(void *p, const double *a, const double *b, double diff, double std,
              unsigned int now_ms) {
  Ekf *e = p;
  tdoaMeasurement_t t;
  memset(&t, 0, sizeof t);
  t.anchorPositions[0].x = a[0]; t.anchorPositions[0].y = a[1]; t.anchorPositions[0].z = a[2];
  t.anchorPositions[1].x = b[0]; t.anchorPositions[1].y = b[1]; t.anchorPositions[1].z = b[2];
  t.distanceDiff = diff; t.stdDev = std;
  kalmanCoreUpdateWithTdoa(&e->data, &t, now_ms, &e->outlier);
}
void ekf_finalize(void *p) { kalmanCoreFinalize(&((Ekf *)p)->data); }
void ekf_noise(void *p, unsigned int now_ms) {
  Ekf *e = p;
  kalmanCoreAddProcessNoise(&e->data, &e->params, now_ms);
}
void ekf_predict(void *p, const double *acc, const double *gyro, unsigned int now_ms, int flying) {
  Ekf *e = p;
  Axis3f a, g;
  a.x = acc[0]; a.y = acc[1]; a.z = acc[2];
  g.x = gyro[0]; g.y = gyro[1]; g.z = gyro[2];
  kalmanCorePredict(&e->data, &e->params, &a, &g, now_ms, flying != 0);
}
void ekf_state(void *p, double *out) { /* S (9), q (4), P (81, row major) */
  Ekf *e = p;
  for (int i = 0; i < KC_STATE_DIM; i++) out[i] = e->data.S[i];
  for (int i = 0; i < 4; i++) out[9 + i] = e->data.q[i];
  for (int i = 0; i < KC_STATE_DIM; i++)
    for (int j = 0; j < KC_STATE_DIM; j++) out[13 + KC_STATE_DIM * i + j] = e->data.P[i][j];
}
"""


def to_double(text: str) -> str:
    """C text with float → double, the f-suffixed libm calls and literals in double."""
    lines = text.split("\n")
    for k, line in enumerate(lines):
        if not line.lstrip().startswith("#include"):  # <float.h> stays
            line = _FLOAT.sub("double", line)
            line = _LIBM.sub(lambda m: m.group(1) + "(", line)
            lines[k] = _LITERAL.sub(lambda m: m.group(1), line)
    return "\n".join(lines)


def _sine_table() -> str:
    values = ", ".join(repr(math.sin(2 * math.pi * i / 512)) for i in range(513))
    return f'#include "arm_math.h"\nconst double sinTable_f32[513] = {{{values}}};\n'


def build(firmware: Path, folder: Path, precision: str) -> Path:
    """Copy, rewrite (``precision="double"``) and compile into ``folder``: the library's path."""
    rewrite = to_double if precision == "double" else (lambda text: text)
    tree = folder / f"src_{precision}"
    if tree.exists():
        shutil.rmtree(tree)
    for inc in _INCLUDE:
        (tree / inc).mkdir(parents=True, exist_ok=True)
        for header in (firmware / inc).glob("*.h"):
            (tree / inc / header.name).write_text(rewrite(header.read_text(errors="replace")))
    sources = list(_SOURCES) + ([] if precision == "double" else [_TABLE_SOURCE])
    for src in sources:
        (tree / src).parent.mkdir(parents=True, exist_ok=True)
        (tree / src).write_text(rewrite((firmware / src).read_text(errors="replace")))
    (tree / "shim.c").write_text(_SHIM)
    compiled = [str(tree / s) for s in sources] + [str(tree / "shim.c")]
    if precision == "double":
        (tree / "sine_table.c").write_text(_sine_table())
        compiled.append(str(tree / "sine_table.c"))
    lib = folder / f"libfirmware_ekf_{precision}.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-ffp-contract=off", "-fno-strict-aliasing",
                    "-DUNIT_TEST_MODE", "-w", *(f"-I{tree / inc}" for inc in _INCLUDE), *compiled,
                    "-o", str(lib), "-lm"], check=True)
    return lib


class FirmwareLib:
    """The firmware's filter from :func:`build`, with the interface of ekf_lockstep.Firmware."""

    def __init__(self, lib: Path, flying: bool, t0_ms: int, step_ms: int) -> None:
        self._lib = ctypes.CDLL(str(lib))
        self._lib.ekf_new.restype = ctypes.c_void_p
        d, p, u = ctypes.c_double, ctypes.c_void_p, ctypes.c_uint
        self._lib.ekf_distance.argtypes = (p, p, d, d)
        self._lib.ekf_tdoa.argtypes = (p, p, p, d, d, u)
        self._lib.ekf_finalize.argtypes = (p,)
        self._lib.ekf_noise.argtypes = (p, u)
        self._lib.ekf_predict.argtypes = (p, p, p, u, ctypes.c_int)
        self._lib.ekf_state.argtypes = (p, p)
        self._lib.ekf_free.argtypes = (p,)
        self._e = self._lib.ekf_new(t0_ms)
        self.flying, self.step_ms = flying, step_ms
        self._out = np.zeros(94)
        self._read()

    def __del__(self) -> None:
        if getattr(self, "_e", None):
            self._lib.ekf_free(self._e)

    def _read(self) -> None:
        self._lib.ekf_state(self._e, self._out.ctypes.data)
        self.S, self.q, self.P = self._out[0:9], self._out[9:13], self._out[13:].reshape(9, 9)

    @staticmethod
    def _vec(v) -> np.ndarray:
        return np.ascontiguousarray(v, dtype=float)

    def measure(self, mode: int, z: float, a, b, std: float, now: int) -> None:
        a, b = self._vec(a), self._vec(b)
        if mode == 0:
            self._lib.ekf_distance(self._e, a.ctypes.data, z, std)
        else:
            self._lib.ekf_tdoa(self._e, a.ctypes.data, b.ctypes.data, z, std, now)
        self._read()

    def finalize(self) -> None:
        self._lib.ekf_finalize(self._e)
        self._read()

    def step(self, acc, gyro, now: int) -> None:
        for ms in range(1, self.step_ms):
            self._lib.ekf_noise(self._e, now + ms)
        acc, gyro = self._vec(acc), self._vec(gyro)
        self._lib.ekf_predict(self._e, acc.ctypes.data, gyro.ctypes.data, now + self.step_ms,
                              int(self.flying))
        self._lib.ekf_noise(self._e, now + self.step_ms)
        self._read()

    def prior(self) -> dict[str, np.ndarray]:
        return {"pos": self.S[0:3].copy(), "vel_body": self.S[3:6].copy(), "q": self.q.copy(),
                "P": self.P.copy()}
