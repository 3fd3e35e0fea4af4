"""benchmarks/_firmware_double.py's rewriting of the firmware's C text into double precision
(the lockstep's ``--precision double``; the firmware itself is not needed): every float type,
single-precision libm call and float literal becomes its double form, nothing else changes."""

from __future__ import annotations

import math

from bench_helpers import benchmark_module


def _module():  # noqa: ANN202 - the benchmark helper as a module
    return benchmark_module("_firmware_double")


def test_float_types_calls_and_literals_become_double() -> None:
    to_double = _module().to_double
    text = ("#include <float.h>\n"
            "typedef float float32_t;\n"
            "static inline float f(float x) { return sqrtf(powf(x, 2) + fabsf(x)) * 9.81f; }\n"
            "float a = 1e-6f, b = .5f, c = 2.f, d = 1.0E+3F, e = fminf(a, fmaxf(b, asinf(c)));\n"
            "int mask = 0x1f; float32_t ok = float32_value; float floats;\n")
    want = ("#include <float.h>\n"
            "typedef double float32_t;\n"
            "static inline double f(double x) { return sqrt(pow(x, 2) + fabs(x)) * 9.81; }\n"
            "double a = 1e-6, b = .5, c = 2., d = 1.0E+3, e = fmin(a, fmax(b, asin(c)));\n"
            "int mask = 0x1f; float32_t ok = float32_value; double floats;\n")
    # the type is rewritten as a whole word only: 'floats' and 'float32_value' stay
    assert to_double(text) == want


def test_the_sine_table_is_sin_at_the_cmsis_points_in_double() -> None:
    table = _module()._sine_table()
    values = [float(v) for v in table.split("{", 1)[1].split("}", 1)[0].split(",")]
    assert len(values) == 513  # FAST_MATH_TABLE_SIZE + 1
    assert all(v == math.sin(2 * math.pi * i / 512) for i, v in enumerate(values))  # exact repr
