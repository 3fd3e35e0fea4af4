"""C sources of one FMU: CasADi-generated model functions plus the table the wrapper reads.

The generic core ``c/niswarm_core.c`` (instance, step, FMU state) and one thin wrapper per
standard (``c/niswarm_fmi2.c`` or ``c/niswarm_fmi3.c``, the entry points) are the same for
every model; what differs is ``<id>_casadi.c`` (CasADi CodeGenerator output, functions named
``<id>_ode`` etc.) and ``<id>_model.c`` (the constant ``NswModel`` table: sizes, names, start
values, GUID).  The FMI 2.0 and the FMI 3.0 FMU of a model share all of it but the wrapper.
Everything here is a pure function of the model, so the sources are reproducible.
"""

from __future__ import annotations

import enum
import itertools
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from niswarm.models import ContinuousModel, DiscreteModel, LinearModel, StaticModel

__all__ = ["AnyModel", "CodegenOptions", "DEFAULT_CODEGEN", "ModelKind", "FmuSources", "generate_sources",
           "check_fmi_version", "inline_min_max", "mark_unused_parameters", "model_kind", "normalised_model",
           "GUID_PLACEHOLDER", "WRAPPER_FILES", "FMI_VERSIONS", "wrapper_files"]

GUID_PLACEHOLDER = "{00000000-0000-0000-0000-000000000000}"
_C_DIR = Path(__file__).with_name("c")
FMI_VERSIONS = (2, 3)
_CORE_FILES = ("niswarm_core.c", "niswarm_core.h", "niswarm_model.h")
WRAPPER_FILES = ("niswarm_fmi2.c", *_CORE_FILES)  # the FMI 2.0 set (wrapper_files(2))
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
# A function definition as CasADi's CodeGenerator writes one: on one line, ending in '{',
# the body closed by a '}' alone on its line.
_DEFINITION = re.compile(r"^(?:static|CASADI_SYMBOL_EXPORT)\b[^;{]*\(([^()]*)\)\s*\{$")
_PARAMETER = re.compile(r"([A-Za-z_]\w*)\s*(?:\[[^\]]*\])?\s*$")
# CasADi's C99 branch of its fmin / fmax helpers: a libm call through the PLT per use.
_LIBM_MIN_MAX = {"return fmin(x, y);": "return (x < y || y != y) ? x : y;",
                 "return fmax(x, y);": "return (x > y || y != y) ? x : y;"}


@dataclass(frozen=True, slots=True)
class CodegenOptions:
    """How the model's CasADi functions become C (every option keeps IEEE arithmetic:
    each one removes or moves operations, none rewrites one, so results are bit-identical
    with every option on or off; ``tests/test_fmu_codegen_options.py`` checks it).

    Attributes:
        cse: common-subexpression elimination (``casadi.cse``) on every SX function.
        hoist_invariants: evaluate the parts of ``ode(x, u, p)`` that depend on the inputs
            and parameters only (``casadi.extract_parametric``) once per ``fmi2DoStep``
            instead of in every RK4 stage (inputs are held over the step); for a model with
            a discrete update after every sub-step (a tick) also the parts that depend on the
            states of zero derivative (the tick holds them over the sub-step), the inputs and
            the parameters only, once per sub-step (``ode_held``).
        inline_min_max: CasADi's ``fmin``/``fmax`` helpers as inline comparisons with
            C99's NaN rule (a NaN argument yields the other one) instead of libm calls.
        share_correction: a :class:`~niswarm.models.DiscreteModel`'s ``output(x, u, p)``
            and ``update(x, u, p, h)`` evaluate their common part — every subexpression
            free of ``h`` (a filter's measurement correction), ``casadi.extract_parametric``
            of both after one CSE — once per step: ``correct(x, u, p) -> c`` when the
            outputs are computed (kept with them) or, unread, at the ``fmi2DoStep``; then
            ``output(x, u, p, c)`` and ``update(x, u, p, h, c)``.
    """

    cse: bool = True
    hoist_invariants: bool = True
    inline_min_max: bool = True
    share_correction: bool = True


DEFAULT_CODEGEN = CodegenOptions()


class ModelKind(enum.Enum):
    """How fmi2DoStep advances the state (values match ``NswKind`` in niswarm_model.h)."""

    ODE = "NSW_KIND_ODE"        # fixed-step RK4 of ode(x, u, p)
    LINEAR = "NSW_KIND_LINEAR"  # exact zero-order-hold discretisation of (A, B)
    STATIC = "NSW_KIND_STATIC"  # no state: y = output(t, u, p) at the FMU's current time
    DISCRETE = "NSW_KIND_DISCRETE"  # x <- update(x, u, p, h) once per step


AnyModel = ContinuousModel | LinearModel | StaticModel | DiscreteModel


@dataclass(frozen=True, slots=True)
class FmuSources:
    """The text of every file under ``sources/``; ``compiled`` lists the C files to build."""

    files: tuple[tuple[str, str], ...]  # (file name, text), sorted by name
    compiled: tuple[str, ...]


def normalised_model(model: AnyModel) -> ContinuousModel:
    """The model as a :class:`ContinuousModel` (for ports and dependency analysis)."""
    return (model.as_continuous() if isinstance(model, LinearModel | StaticModel | DiscreteModel)
            else model)


def model_kind(model: AnyModel) -> ModelKind:
    """How the FMU of ``model`` steps."""
    if isinstance(model, LinearModel):
        return ModelKind.LINEAR
    if isinstance(model, DiscreteModel):
        return ModelKind.DISCRETE
    return ModelKind.STATIC if isinstance(model, StaticModel) else ModelKind.ODE


def check_model(model: AnyModel) -> None:
    """Raise ValueError naming the first thing that makes ``model`` unbuildable."""
    if not isinstance(model, ContinuousModel | LinearModel | StaticModel | DiscreteModel):
        raise TypeError(f"'model' must be a ContinuousModel, LinearModel, StaticModel or "
                        f"DiscreteModel "
                        f"(got {type(model).__name__})")
    if not _IDENT.match(model.name):
        raise ValueError(f"model name must be a C identifier (got {model.name!r})")
    problems = model.check()
    if problems:
        raise ValueError(f"model {model.name!r} is inconsistent: " + "; ".join(problems))
    names = [v.name for v in (*model.inputs, *model.outputs, *model.parameters)]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"model {model.name!r}: variable names must be unique (repeated: {dup})")
    if "integration_step" in names:
        raise ValueError(f"model {model.name!r}: 'integration_step' is reserved for the FMU")
    for v in (*model.inputs, *model.parameters):
        if not _finite(v.start):
            raise ValueError(f"model {model.name!r}: start of {v.name!r} must be finite "
                             f"(got {v.start})")


def _check_tick(model: AnyModel, integration_step: float) -> None:
    """A model whose discrete update is a clock tick (``extra["tick"]`` [s]) runs it once per
    integration sub-step: the integration step must be that tick."""
    tick = getattr(model, "extra", {}).get("tick")
    if isinstance(model, ContinuousModel) and model.update is not None and tick is not None \
            and abs(integration_step - float(tick)) > 1e-12 * float(tick):
        raise ValueError(f"model {model.name!r} needs integration_step = {float(tick):g} s (its discrete "
                         f"update is a {1.0 / float(tick):g} Hz tick; got {integration_step:g} s)")


def _finite(v: float) -> bool:
    return v == v and v not in (float("inf"), float("-inf"))


def _dense_parts(fun: ca.Function, cse: bool) -> tuple[list, list]:
    """Dense column inputs of ``fun`` and its outputs on them, flattened column-major
    (SX when ``fun`` is SX-evaluable and has no short-circuiting branch, else MX); common
    subexpressions merged (SX, ``cse``; the SX functions an MX one calls merge their own)."""
    for k in range(fun.n_in()):
        if not fun.sparsity_in(k).is_dense():
            raise ValueError(f"function {fun.name()!r}: input {k} must be dense")
    if _branches(fun):  # SX would evaluate both branches: keep MX (its Switch is an if in C)
        args = [ca.MX.sym(fun.name_in(k), fun.numel_in(k)) for k in range(fun.n_in())]
        outs = fun.call([ca.reshape(a, fun.size_in(k)) for k, a in enumerate(args)], True, False)  # inlined
        return args, [ca.densify(ca.reshape(o, o.numel(), 1)) for o in outs]
    try:
        args = [ca.SX.sym(fun.name_in(k), fun.numel_in(k)) for k in range(fun.n_in())]
        outs = fun.call([ca.reshape(a, fun.size_in(k)) for k, a in enumerate(args)])
    except RuntimeError:  # not SX-evaluable (e.g. an MX-only operation): keep MX
        args = [ca.MX.sym(fun.name_in(k), fun.numel_in(k)) for k in range(fun.n_in())]
        outs = fun.call([ca.reshape(a, fun.size_in(k)) for k, a in enumerate(args)])
    # Column-major flattening: matrices reach C in the order the wrapper indexes them.
    flat = [ca.densify(ca.reshape(o, o.numel(), 1)) for o in outs]
    if cse and flat and isinstance(flat[0], ca.SX):
        flat = list(ca.cse(flat))
    return args, flat


def _branches(fun: ca.Function) -> bool:
    """Whether ``fun`` is an MX function with a short-circuiting ``if_else`` (a Switch call)."""
    return fun.is_a("MXFunction") and any(
        fun.instruction_MX(k).is_call() and fun.instruction_MX(k).which_function().class_name() == "Switch"
        for k in range(fun.n_instructions()))


def _dense_function(name: str, fun: ca.Function, options: CodegenOptions) -> ca.Function:
    """``fun`` renamed to ``name`` with dense column inputs and dense outputs."""
    args, flat = _dense_parts(fun, options.cse)
    return ca.Function(name, args, flat, [fun.name_in(k) for k in range(fun.n_in())],
                       [fun.name_out(k) for k in range(fun.n_out())])


def _ode_functions(ident: str, ode: ca.Function, options: CodegenOptions,
                   ticked: bool = False) -> dict[str, ca.Function]:
    """``ode`` (x, u, p) -> xdot; with ``hoist_invariants`` (SX only) split into
    ``ode_invariants`` (u, p) -> c, every subexpression free of x, and ``ode``
    (x, u, p, c) -> xdot, the same graph with c in their place.  ``ticked`` (the model has a
    discrete update after every sub-step): the states of zero derivative are held over a
    sub-step (only the update moves them), so ``ode_held`` (x, u, p, c) -> d, every
    remaining subexpression of those states, u, p and c only, once per sub-step, and
    ``ode`` (x, u, p, [c; d])."""
    args, (xdot,) = _dense_parts(ode, options.cse)
    names = [ode.name_in(k) for k in range(ode.n_in())]
    if not (options.hoist_invariants and isinstance(xdot, ca.SX)):
        return {"ode": ca.Function(f"{ident}_ode", args, [xdot], names, ["xdot"])}
    x, u, p = args
    rest, symbols, invariants = ca.extract_parametric(xdot, ca.vertcat(u, p))
    c = ca.vertcat(*symbols) if symbols else ca.SX(0, 1)
    values = ca.vertcat(*invariants) if symbols else ca.SX(0, 1)
    held = _held_part(x, u, p, c, rest) if ticked else None
    if not symbols and held is None:
        return {"ode": ca.Function(f"{ident}_ode", args, [xdot], names, ["xdot"])}
    out = {}
    if held is not None:
        rest, d, held_values = held
        if options.cse:
            rest, held_values = ca.cse([rest, held_values])
        out["ode_held"] = ca.Function(f"{ident}_ode_held", [x, u, p, c], [held_values], [*names, "c"], ["d"])
        c = ca.vertcat(c, d)
    elif options.cse:
        rest, values = ca.cse([rest, values])
    out["ode"] = ca.Function(f"{ident}_ode", [x, u, p, c], [rest], [*names, "c"], ["xdot"])
    if symbols:
        if options.cse:
            (values,) = ca.cse([values])
        out["ode_invariants"] = ca.Function(f"{ident}_ode_invariants", [u, p], [values], names[1:], ["c"])
    return out


def _held_part(x: ca.SX, u: ca.SX, p: ca.SX, c: ca.SX, rest: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX] | None:
    """``(rest, d, values)``: ``rest`` with every subexpression of the held states (zero
    derivative), ``u``, ``p`` and ``c`` only replaced by the symbols ``d`` of ``values``;
    None when there is none (or no held state)."""
    held = [i for i in range(x.numel()) if rest[i].is_zero()]
    if not held:
        return None
    rest2, symbols, values = ca.extract_parametric(rest, ca.vertcat(*(x[i] for i in held), u, p, c))
    if not symbols or not ca.depends_on(ca.vertcat(*values), x):
        return None
    return rest2, ca.vertcat(*symbols), ca.vertcat(*values)


def _discrete_functions(ident: str, output: ca.Function, update: ca.Function,
                        options: CodegenOptions) -> dict[str, ca.Function]:
    """``output`` (x, u, p) -> y and ``update`` (x, u, p, h) -> x_next split into
    ``correct`` (x, u, p) -> c, the largest subexpressions of either free of h, and
    ``output`` (x, u, p, c), ``update`` (x, u, p, h, c): the same graphs with c in their
    place.  The two unsplit when nothing is shared (or the functions are MX only)."""
    plain = {"update": _dense_function(f"{ident}_update", update, options),
             "output": _dense_function(f"{ident}_output", output, options)}
    args = [ca.SX.sym(update.name_in(k), update.numel_in(k)) for k in range(4)]
    try:
        (y,) = output.call([ca.reshape(a, output.size_in(k)) for k, a in enumerate(args[:3])])
        (x_next,) = update.call([ca.reshape(a, update.size_in(k)) for k, a in enumerate(args)])
    except RuntimeError:  # not SX-evaluable
        return plain
    y, x_next = (ca.densify(ca.reshape(e, e.numel(), 1)) for e in (y, x_next))
    y, x_next = ca.cse([y, x_next])  # the two copies of the correction become one
    x, u, p, h = args
    rest, symbols, parts = ca.extract_parametric(ca.vertcat(y, x_next), ca.vertcat(x, u, p))
    if not symbols or not ca.depends_on(ca.vertcat(*parts), ca.vertcat(x, u)):
        return plain
    c, values = ca.vertcat(*symbols), ca.vertcat(*parts)
    y_rest, x_rest = rest[:y.numel()], rest[y.numel():]
    if options.cse:
        values, y_rest, x_rest = ca.cse([values, y_rest, x_rest])
    names = [update.name_in(k) for k in range(4)]
    return {"correct": ca.Function(f"{ident}_correct", [x, u, p], [values], names[:3], ["c"]),
            "output": ca.Function(f"{ident}_output", [x, u, p, c], [y_rest],
                                  [*names[:3], "c"], [output.name_out(0)]),
            "update": ca.Function(f"{ident}_update", [x, u, p, h, c], [x_rest],
                                  [*names, "c"], [update.name_out(0)])}


def _casadi_functions(model: AnyModel, options: CodegenOptions) -> dict[str, ca.Function]:
    ident = model.name
    if isinstance(model, StaticModel):
        return {"output": _dense_function(f"{ident}_output", model.output, options)}
    if isinstance(model, DiscreteModel):
        if options.share_correction:
            return {**_discrete_functions(ident, model.output, model.update, options),
                    "init": _dense_function(f"{ident}_init", model.init, options)}
        return {"update": _dense_function(f"{ident}_update", model.update, options),
                "output": _dense_function(f"{ident}_output", model.output, options),
                "init": _dense_function(f"{ident}_init", model.init, options)}
    if isinstance(model, LinearModel):
        mats = _dense_function(f"{ident}_matrices", model.matrices, options)
        return {"matrices": mats, "init": _dense_function(f"{ident}_init", model.init, options)}
    funs = {**_ode_functions(ident, model.ode, options, ticked=model.update is not None),
            "output": _dense_function(f"{ident}_output", model.output, options),
            "init": _dense_function(f"{ident}_init", model.init, options)}
    if model.project is not None:
        funs["project"] = _dense_function(f"{ident}_project", model.project, options)
    if model.update is not None:
        funs["update"] = _dense_function(f"{ident}_update", model.update, options)
    return funs


def _moving_states(ode: ca.Function, nx: int) -> int:
    """How many leading states may have a nonzero derivative: 1 + the last whose ``xdot``
    entry is not the constant 0 (``nx`` when ``ode`` is not SX)."""
    if not ode.is_a("SXFunction"):
        return nx
    (xdot,) = ode.call(ode.sx_in())
    moving = [i for i in range(xdot.numel()) if not xdot[i].is_zero()]
    return 1 + moving[-1] if moving else 0


def _parameter_names(params: str) -> list[str]:
    names = []
    for param in params.split(","):
        match = _PARAMETER.search(param.strip())
        if param.strip() not in ("", "void") and match:
            names.append(match.group(1))
    return names


def mark_unused_parameters(code: str) -> str:
    """``code`` with ``(void)name;`` at the top of each function body not using ``name``.

    CasADi's generated functions take ``iw``, ``w`` and ``mem`` whether they use them or
    not; the casts let the FMU's sources compile cleanly under ``-Wall -Wextra``
    (``-Wunused-parameter``), as ``fmpy compile --all-warnings --warning-as-error`` does.
    """
    lines = code.split("\n")
    out = []
    for i, line in enumerate(lines):
        out.append(line)
        match = _DEFINITION.match(line)
        if match is None:
            continue
        body = "\n".join(itertools.takewhile(lambda text: text != "}", lines[i + 1:]))
        unused = [n for n in _parameter_names(match.group(1))
                  if not re.search(rf"\b{re.escape(n)}\b", body)]
        if unused:
            out.append("  " + " ".join(f"(void){n};" for n in unused))
    return "\n".join(out)


def inline_min_max(code: str) -> str:
    """``code`` with CasADi's ``casadi_fmin``/``casadi_fmax`` helpers computing inline.

    CasADi's helpers call libm's ``fmin``/``fmax`` (through the PLT of a shared library:
    a call per use, some 25 per quadcopter ODE evaluation).  The replacements return what
    C99 requires of ``fmin``/``fmax``: the smaller (larger) argument, the other one when
    exactly one is a NaN, and for equal arguments the second (C leaves the sign of a zero
    result open; glibc's x86-64 ``fmin`` also returns the second).

    Raises:
        ValueError: ``code`` has a ``casadi_fmin``/``casadi_fmax`` helper of another shape
            (a CasADi version whose text this does not know): nothing is replaced silently.
    """
    for old, new in _LIBM_MIN_MAX.items():
        helper = "casadi_fmin" if "fmin" in old else "casadi_fmax"
        if f"casadi_real {helper}(" in code:
            if code.count(old) != 1:
                raise ValueError(f"unexpected CasADi {helper} helper: cannot inline it")
            code = code.replace(old, new)
    return code


def _casadi_code(ident: str, funs: dict[str, ca.Function],
                 options: CodegenOptions) -> tuple[str, str]:
    cg = ca.CodeGenerator(f"{ident}_casadi", {"with_header": True, "casadi_real": "double",
                                              "casadi_int": "long long int"})
    for key in sorted(funs):
        cg.add(funs[key])
    with tempfile.TemporaryDirectory(prefix="niswarm_cg_") as tmp:
        cg.generate(f"{tmp}/")
        c_text = mark_unused_parameters(Path(tmp, f"{ident}_casadi.c").read_text())
        h_text = Path(tmp, f"{ident}_casadi.h").read_text()
    if options.inline_min_max:
        c_text = inline_min_max(c_text)
    return c_text, h_text


def _c_string(s: str) -> str:
    """A C string literal of ``s`` (UTF-8; non-ASCII bytes as 3-digit octal escapes)."""
    out = []
    for byte in s.encode("utf-8"):
        ch = chr(byte)
        if ch in '"\\?':
            out.append("\\" + ch)
        elif 32 <= byte < 127:
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def _c_array(ctype: str, name: str, items: list[str]) -> str:
    body = ", ".join(items) if items else "0"  # C has no empty initialiser list: one zero
    return f"static {ctype} {name}[] = {{{body}}};\n"


def _fn_entry(ident: str, key: str, present: bool) -> str:
    if not present:
        return "{NULL, NULL}"
    return f"{{{ident}_{key}, {ident}_{key}_work}}"


def _model_table(model: AnyModel, funs: dict[str, ca.Function],
                 integration_step: float, guid: str) -> str:
    ident = model.name
    kind = model_kind(model)
    nx, nu, ny, np_ = (0 if kind is ModelKind.STATIC else len(model.states), len(model.inputs), len(model.outputs),
                       len(model.parameters))
    lines = [f"/* {ident}_model.c: niswarm model table (generated; do not edit). */\n",
             "#include <stddef.h>\n", '#include "niswarm_model.h"\n',
             f'#include "{ident}_casadi.h"\n\n',
             _c_array("const char *const", "input_names", [_c_string(v.name) for v in model.inputs]),
             _c_array("const char *const", "output_names",
                      [_c_string(v.name) for v in model.outputs]),
             _c_array("const char *const", "parameter_names",
                      [_c_string(v.name) for v in model.parameters]),
             _c_array("const double", "input_start", [repr(float(v.start)) for v in model.inputs]),
             _c_array("const double", "parameter_start",
                      [repr(float(v.start)) for v in model.parameters]),
             "\nNSW_HIDDEN const NswModel nsw_model = {\n",
             f"    {_c_string(ident)},\n    {_c_string(guid)},\n    {kind.value},\n",
             f"    {nx}, {nu}, {ny}, {np_},\n",
             f"    {1 if kind is ModelKind.ODE else 0}, {repr(float(integration_step))},\n",
             "    input_names, output_names, parameter_names,\n",
             "    input_start, parameter_start,\n"]
    entries = [_fn_entry(ident, key, key in funs)
               for key in ("ode", "output", "init", "project", "matrices", "update")]
    noise = getattr(model, "noise", None)
    entries.append(", ".join(str(v) for v in (
        (noise.first, noise.count, noise.counter, noise.seed_parameter) if noise is not None
        else (-1, 0, -1, -1))))
    entries.append(_fn_entry(ident, "ode_invariants", "ode_invariants" in funs))
    entries.append(str(funs["ode_invariants"].numel_out(0) if "ode_invariants" in funs else 0))
    entries.append(_fn_entry(ident, "correct", "correct" in funs))
    entries.append(str(funs["correct"].numel_out(0) if "correct" in funs else 0))
    entries.append(_fn_entry(ident, "ode_held", "ode_held" in funs))
    entries.append(str(funs["ode_held"].numel_out(0) if "ode_held" in funs else 0))
    entries.append(str(_moving_states(funs["ode"], nx) if "ode" in funs else nx))
    lines.append("    " + ",\n    ".join(entries) + "\n};\n")
    return "".join(lines)


def check_fmi_version(fmi: object) -> int:
    """``fmi`` as a supported FMI major version (2 or 3), else ValueError naming it."""
    if isinstance(fmi, bool) or fmi not in FMI_VERSIONS:
        raise ValueError(f"'fmi' must be one of {', '.join(map(str, FMI_VERSIONS))} (got {fmi!r})")
    return int(fmi)  # type: ignore[call-overload]


def wrapper_files(fmi: int) -> tuple[str, ...]:
    """The hand-written C files of an FMI ``fmi`` FMU: the shared core and its wrapper."""
    return (f"niswarm_fmi{check_fmi_version(fmi)}.c", *_CORE_FILES)


def generate_sources(model: AnyModel, *, integration_step: float,
                     guid: str = GUID_PLACEHOLDER,
                     options: CodegenOptions = DEFAULT_CODEGEN, fmi: int = 2) -> FmuSources:
    """Every C source of the FMI ``fmi`` (2 or 3) FMU of ``model`` (core, the standard's
    wrapper, CasADi code, model table), generated with ``options``."""
    check_model(model)
    _check_tick(model, integration_step)
    wrappers = wrapper_files(fmi)
    ident = model.name
    funs = _casadi_functions(model, options)
    c_text, h_text = _casadi_code(ident, funs, options)
    files = {f"{ident}_casadi.c": c_text, f"{ident}_casadi.h": h_text,
             f"{ident}_model.c": _model_table(model, funs, integration_step, guid)}
    for name in wrappers:
        files[name] = (_C_DIR / name).read_text()
    compiled = tuple(sorted(n for n in files if n.endswith(".c")))
    return FmuSources(files=tuple(sorted(files.items())), compiled=compiled)
