"""Internals: niswarm's own FMI 2.0 ctypes binding, and the fmpy API it still relies on."""

from __future__ import annotations

import ctypes
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description

from niswarm.fmus import build_fmu, extract_fmu, fmi_header_dir
from niswarm.models import controller_model, double_integrator_model
from niswarm.orchestrator.master import _fmi2 as fmi2

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads /proc/self/maps (Linux only)")


@pytest.fixture(scope="module")
def di_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fmi2")
    return extract_fmu(build_fmu(double_integrator_model(), out).path, out / "di")


def _guid(unzip: Path) -> str:
    return read_model_description(str(unzip)).guid


def _instance(lib: fmi2.Fmi2Library, unzip: Path, name: str) -> fmi2.Fmi2Instance:
    return fmi2.Fmi2Instance(lib, instance_name=name, guid=_guid(unzip),
                             resource_uri=(unzip / "resources").as_uri())


def _mapped(path: Path) -> bool:
    return str(path.resolve()) in Path("/proc/self/maps").read_text()


def _vr(*refs: int) -> ctypes.Array:
    return (ctypes.c_uint32 * len(refs))(*refs)


def test_a_double_integrator_runs_through_the_binding(di_dir: Path) -> None:
    md = read_model_description(str(di_dir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    lib = fmi2.Fmi2Library.for_fmu(di_dir, md.coSimulation.modelIdentifier)
    inst = _instance(lib, di_dir, "di")
    assert inst.setup_experiment(start_time=0.0, stop_time=1.0) == fmi2.Fmi2Status.OK
    assert inst.enter_initialization_mode() == 0 and inst.exit_initialization_mode() == 0
    one = (ctypes.c_double * 1)(1.0)
    assert inst.set_real(_vr(vr["a_cmd.x"]), 1, one) == 0
    for k in range(10):
        assert inst.do_step(k * 0.1, 0.1) == 0
    out = (ctypes.c_double * 2)()
    assert inst.get_real(_vr(vr["pos.x"], vr["vel.x"]), 2, out) == 0
    assert list(out) == pytest.approx([0.5, 1.0], abs=1e-12)  # p = a t^2 / 2, v = a t
    assert inst.terminate() == 0
    inst.free()
    inst.free()  # idempotent


def test_the_library_is_unloaded_with_its_last_instance_and_reloads(di_dir: Path) -> None:
    lib = fmi2.Fmi2Library.for_fmu(di_dir, "double_integrator")
    assert not lib.loaded and not _mapped(lib.path)
    first, second = _instance(lib, di_dir, "a"), _instance(lib, di_dir, "b")
    assert lib.users == 2 and _mapped(lib.path)
    first.free()
    assert lib.loaded and _mapped(lib.path)  # the other instance still runs in it
    assert second.setup_experiment(start_time=0.0) == 0
    second.free()
    assert lib.users == 0 and not lib.loaded and not _mapped(lib.path)
    again = _instance(lib, di_dir, "c")  # loads anew
    assert again.setup_experiment(start_time=0.0) == 0
    again.free()
    assert not _mapped(lib.path)
    with pytest.raises(RuntimeError, match="freed instance"):
        again.do_step(0.0, 0.1)  # never reaches the unloaded code
    with pytest.raises(RuntimeError, match="released more often"):
        lib.release()


def test_a_refused_instantiation_carries_the_fmu_log_and_releases(di_dir: Path) -> None:
    lib = fmi2.Fmi2Library.for_fmu(di_dir, "double_integrator")
    with pytest.raises(fmi2.Fmi2InstantiateError, match="GUID '{bad}' does not match") as exc:
        fmi2.Fmi2Instance(lib, instance_name="x", guid="{bad}", resource_uri="file:///")
    assert exc.value.messages and exc.value.messages[0].startswith("[Error] ")
    assert lib.users == 0 and not _mapped(lib.path)


def test_memory_callbacks_are_libc_itself(di_dir: Path) -> None:
    lib = fmi2.Fmi2Library.for_fmu(di_dir, "double_integrator")
    inst = _instance(lib, di_dir, "m")
    libc = ctypes.CDLL(None)
    for field, symbol in (("allocateMemory", "calloc"), ("freeMemory", "free")):
        ours = ctypes.cast(getattr(inst._callbacks, field), ctypes.c_void_p).value
        assert ours == ctypes.cast(getattr(libc, symbol), ctypes.c_void_p).value
    assert inst.function_address("fmi2DoStep") == \
        ctypes.cast(ctypes.CDLL(str(lib.path)).fmi2DoStep, ctypes.c_void_p).value
    inst.free()


def test_a_library_without_an_fmi_function_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "partial.c"
    src.write_text("void *fmi2Instantiate(void) { return 0; }\n")
    so = tmp_path / "partial.so"
    subprocess.run(["gcc", "-shared", "-fPIC", str(src), "-o", str(so)], check=True)
    lib = fmi2.Fmi2Library(so)
    with pytest.raises(OSError, match="missing FMI function"):
        lib.acquire()
    assert not lib.loaded and not _mapped(so)


@pytest.mark.parametrize("ident", ["../x", "a/b", "..", ".", "", "/abs/lib", "a\\b", "c:x",
                                   "x\x00y"])
def test_binary_path_refuses_anything_but_a_plain_name(di_dir: Path, ident: str) -> None:
    with pytest.raises(ValueError, match="not a plain file name"):
        fmi2.binary_path(di_dir, ident)


def test_binary_path_needs_the_platform_binary(di_dir: Path) -> None:
    with pytest.raises(ValueError, match=r"binaries/linux64/other\.so is missing"):
        fmi2.binary_path(di_dir, "other")
    assert fmi2.binary_path(di_dir, "double_integrator") == \
        (di_dir / "binaries" / "linux64" / "double_integrator.so").resolve()


# ---------------------------------------------------------------- the fmpy API niswarm uses

def _version(text: str) -> tuple[int, ...]:
    return tuple(int(p) for p in re.findall(r"\d+", text)[:3])


def test_fmpy_is_in_the_pinned_range() -> None:
    """pyproject.toml pins fmpy to ``>=low,<high``; the fmpy installed here is inside it."""
    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    spec = next(r for r in project["project"]["dependencies"] if r.startswith("fmpy"))
    bounds = dict(re.findall(r"(>=|<)\s*([\d.]+)", spec))
    assert set(bounds) == {">=", "<"}, spec  # an upper bound: fmpy 0.4 may move its API
    assert _version(bounds[">="]) <= _version(fmpy.__version__) < _version(bounds["<"])


def test_fmpy_model_description_fields_niswarm_reads(tmp_path: Path) -> None:
    """Every attribute FmuUnit.open and inspect_fmu read, from a directory and from a file."""
    built = build_fmu(controller_model([[-10.0]], [1.0], [9.0], -1.0, sigma=2.0), tmp_path)
    unzip = extract_fmu(built.path, tmp_path / "x")
    for source in (unzip, unzip / "modelDescription.xml"):
        md = read_model_description(str(source))
        assert (md.fmiVersion, md.modelName) == ("2.0", "sni_controller")
        assert md.coSimulation.modelIdentifier == "sni_controller" and md.modelExchange is None
        assert re.fullmatch(r"\{[0-9a-f-]{36}\}", md.guid)
        assert md.description and md.generationTool.startswith("niswarm")
        files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert "niswarm_fmi2.c" in files
        sigma = next(v for v in md.modelVariables if v.name == "sigma")
        assert (sigma.valueReference, sigma.causality, sigma.variability) == (6, "parameter",
                                                                             "fixed")
        assert (sigma.type, float(sigma.start), sigma.unit, sigma.declaredType) == \
            ("Real", 2.0, "1", None)
        assert isinstance(sigma.description, str)
        deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
        assert deps == {"u.x": ["xi.x"], "u.y": ["xi.y"], "u.z": ["xi.z"]}


def test_fmpy_platform_headers_and_validation() -> None:
    assert fmpy.platform == fmi2.fmi2_platform()  # fmus/_build.py names binaries this way
    assert fmpy.sharedLibraryExtension == fmi2.shared_library_suffix()
    for header in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
        assert (fmi_header_dir() / header).is_file()
    from fmpy.validation import validate_fmu
    assert callable(validate_fmu)
