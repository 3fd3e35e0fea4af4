"""C sources of one FMU: CasADi-generated model functions plus the table the wrapper reads.

The generic wrapper ``c/niswarm_fmi2.c`` is the same for every model; what differs is
``<id>_casadi.c`` (CasADi CodeGenerator output, functions named ``<id>_ode`` etc.) and
``<id>_model.c`` (the constant ``NswModel`` table: sizes, names, start values, GUID).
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

__all__ = ["AnyModel", "ModelKind", "FmuSources", "generate_sources", "mark_unused_parameters",
           "model_kind", "normalised_model", "GUID_PLACEHOLDER", "WRAPPER_FILES"]

GUID_PLACEHOLDER = "{00000000-0000-0000-0000-000000000000}"
_C_DIR = Path(__file__).with_name("c")
WRAPPER_FILES = ("niswarm_fmi2.c", "niswarm_model.h")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
# A function definition as CasADi's CodeGenerator writes one: on one line, ending in '{',
# the body closed by a '}' alone on its line.
_DEFINITION = re.compile(r"^(?:static|CASADI_SYMBOL_EXPORT)\b[^;{]*\(([^()]*)\)\s*\{$")
_PARAMETER = re.compile(r"([A-Za-z_]\w*)\s*(?:\[[^\]]*\])?\s*$")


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


def _finite(v: float) -> bool:
    return v == v and v not in (float("inf"), float("-inf"))


def _dense_function(name: str, fun: ca.Function) -> ca.Function:
    """``fun`` renamed to ``name`` with dense column inputs and dense outputs."""
    for k in range(fun.n_in()):
        if not fun.sparsity_in(k).is_dense():
            raise ValueError(f"function {fun.name()!r}: input {k} must be dense")
    try:
        args = [ca.SX.sym(fun.name_in(k), fun.numel_in(k)) for k in range(fun.n_in())]
        outs = fun.call([ca.reshape(a, fun.size_in(k)) for k, a in enumerate(args)])
    except RuntimeError:  # not SX-evaluable (e.g. an MX-only operation): keep MX
        args = [ca.MX.sym(fun.name_in(k), fun.numel_in(k)) for k in range(fun.n_in())]
        outs = fun.call([ca.reshape(a, fun.size_in(k)) for k, a in enumerate(args)])
    # Column-major flattening: matrices reach C in the order the wrapper indexes them.
    flat = [ca.densify(ca.reshape(o, o.numel(), 1)) for o in outs]
    return ca.Function(name, args, flat, [fun.name_in(k) for k in range(fun.n_in())],
                       [fun.name_out(k) for k in range(fun.n_out())])


def _casadi_functions(model: AnyModel) -> dict[str, ca.Function]:
    ident = model.name
    if isinstance(model, StaticModel):
        return {"output": _dense_function(f"{ident}_output", model.output)}
    if isinstance(model, DiscreteModel):
        return {"update": _dense_function(f"{ident}_update", model.update),
                "output": _dense_function(f"{ident}_output", model.output),
                "init": _dense_function(f"{ident}_init", model.init)}
    if isinstance(model, LinearModel):
        mats = _dense_function(f"{ident}_matrices", model.matrices)
        return {"matrices": mats, "init": _dense_function(f"{ident}_init", model.init)}
    funs = {"ode": _dense_function(f"{ident}_ode", model.ode),
            "output": _dense_function(f"{ident}_output", model.output),
            "init": _dense_function(f"{ident}_init", model.init)}
    if model.project is not None:
        funs["project"] = _dense_function(f"{ident}_project", model.project)
    return funs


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


def _casadi_code(ident: str, funs: dict[str, ca.Function]) -> tuple[str, str]:
    cg = ca.CodeGenerator(f"{ident}_casadi", {"with_header": True, "casadi_real": "double",
                                              "casadi_int": "long long int"})
    for key in sorted(funs):
        cg.add(funs[key])
    with tempfile.TemporaryDirectory(prefix="niswarm_cg_") as tmp:
        cg.generate(f"{tmp}/")
        c_text = mark_unused_parameters(Path(tmp, f"{ident}_casadi.c").read_text())
        h_text = Path(tmp, f"{ident}_casadi.h").read_text()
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
    lines.append("    " + ",\n    ".join(entries) + "\n};\n")
    return "".join(lines)


def generate_sources(model: AnyModel, *, integration_step: float,
                     guid: str = GUID_PLACEHOLDER) -> FmuSources:
    """Every C source of the FMU of ``model`` (wrapper, CasADi code, model table)."""
    check_model(model)
    ident = model.name
    funs = _casadi_functions(model)
    c_text, h_text = _casadi_code(ident, funs)
    files = {f"{ident}_casadi.c": c_text, f"{ident}_casadi.h": h_text,
             f"{ident}_model.c": _model_table(model, funs, integration_step, guid)}
    for name in WRAPPER_FILES:
        files[name] = (_C_DIR / name).read_text()
    compiled = tuple(sorted(n for n in files if n.endswith(".c")))
    return FmuSources(files=tuple(sorted(files.items())), compiled=compiled)
