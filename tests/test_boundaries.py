"""The package boundaries (issue 18 item 8): no module imports another sub-package's
private module or private name, each public object is exported by its own sub-package
(re-exports across sub-packages only where listed here, with the reason), the master exports
the nouns a user needs and not the batch machinery, and every old name still resolves."""

from __future__ import annotations

import ast
import importlib
import re
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"models": "niswarm.models", "fmus": "niswarm.fmus", "orchestrator": "niswarm.orchestrator",
           "viz": "niswarm.viz"}
SUB_PACKAGES = (*FOLDERS.values(), *(f"niswarm.orchestrator.{s}" for s in
                                     ("master", "scenario", "stages", "results", "sweep", "export", "cli")))


def owner(module: str) -> str | None:
    """The sub-package ``module`` belongs to (the deepest one that contains it)."""
    inside = [s for s in SUB_PACKAGES if module == s or module.startswith(s + ".")]
    return max(inside, key=len) if inside else None


def _private(part: str) -> bool:
    return part.startswith("_") and not part.startswith("__")


def _modules() -> list[tuple[Path, str, list[str]]]:
    """(file, its module name, the package its relative imports start from) of every module."""
    out = []
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = [package, *path.relative_to(ROOT / folder).with_suffix("").parts]
            is_package = parts[-1] == "__init__"
            parts = parts[:-1] if is_package else parts
            out.append((path, ".".join(parts), parts if is_package else parts[:-1]))
    return out


def _imports(tree: ast.AST, base: list[str]) -> list[tuple[int, str, list[str]]]:
    """(line, absolute module, names taken from it) of every import in ``tree``, lazy ones too."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            start = base[: len(base) - node.level + 1] if node.level else []
            module = ".".join([*start, *([node.module] if node.module else [])])
            out.append((node.lineno, module, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names]
    return out


def boundary_offenders() -> list[str]:
    """``file:line: module[.name]`` for every import of another sub-package's private module
    (``from ..scenario._format import X`` in the stages) or private name."""
    offenders = []
    for path, name, base in _modules():
        mine = owner(name)
        for line, module, names in _imports(ast.parse(path.read_text(encoding="utf-8")), base):
            home = owner(module)
            if home is None or home == mine:
                continue
            rest = module[len(home):].split(".")
            if any(_private(p) for p in rest) or any(_private(n) for n in names):
                offenders.append(f"{path.relative_to(ROOT)}:{line}: {module} {names}")
    return offenders


def test_the_checker_finds_a_private_import(tmp_path: Path) -> None:
    tree = ast.parse("from ..scenario._format import Scenario\nfrom ..scenario import _load\n"
                     "from ._registry import FEATURES\nfrom niswarm.models._graph import Topology\n")
    found = [(m, n) for _, m, n in _imports(tree, ["niswarm", "orchestrator", "stages"])]
    assert found == [("niswarm.orchestrator.scenario._format", ["Scenario"]),
                     ("niswarm.orchestrator.scenario", ["_load"]),
                     ("niswarm.orchestrator.stages._registry", ["FEATURES"]),
                     ("niswarm.models._graph", ["Topology"])]
    assert owner("niswarm.orchestrator.stages._registry") == "niswarm.orchestrator.stages"
    assert owner("niswarm.orchestrator._run") == "niswarm.orchestrator"
    assert owner("niswarm.models._graph") == "niswarm.models"


def test_no_sub_package_imports_another_ones_private_modules() -> None:
    offenders = boundary_offenders()
    assert not offenders, "\n".join(offenders)


_PRIVATE = re.compile(r"^\s*(?:from|import)\s+niswarm\.[\w.]*\._\w+", re.M)
_PRIVATE_NAMED = re.compile(r"[\"']niswarm\.[\w.]*\._\w+")


def test_no_private_imports_outside_internals_tests() -> None:
    """Tests (except tests/test_internals_*.py), benchmarks and other packages import only
    public names: a ``niswarm.x._module`` import anywhere else is a failure."""
    offenders = []
    files = [*ROOT.glob("tests/*.py"), *ROOT.glob("benchmarks/*.py"),
             *ROOT.glob("models/**/*.py"), *ROOT.glob("fmus/**/*.py"),
             *ROOT.glob("orchestrator/**/*.py"), *ROOT.glob("viz/**/*.py")]
    for path in files:
        if path.name.startswith("test_internals_") or path == Path(__file__).resolve():
            continue
        text = path.read_text(encoding="utf-8")
        package = path.relative_to(ROOT).parts[0]
        for match in [*_PRIVATE.finditer(text), *_PRIVATE_NAMED.finditer(text)]:
            name = match.group(0).strip().split()[-1].strip("\"'")
            own = {"models": "niswarm.models", "fmus": "niswarm.fmus",
                   "orchestrator": "niswarm.orchestrator", "viz": "niswarm.viz"}.get(package)
            if own and name.startswith(own + "."):
                continue  # a package's own private modules
            offenders.append(f"{path.relative_to(ROOT)}: {name}")
    assert not offenders, offenders


# Objects public in more than one sub-package, each with why (everything else: one home).
SHARED = {
    "PlantKind": "niswarm.models (the plant catalogue) and the scenario, whose plant.model field it types",
    "Recording": "the results contract, re-exported by niswarm.viz, which draws it",
    "RecordingError": "as Recording",
    "load_recording": "as Recording",
    "Backend": "niswarm.viz's name for the scenario's ReplayBackend (outputs.replay), what its writers take",
    "__version__": "every sub-package states the version",
}


def test_public_names_are_exported_by_one_sub_package() -> None:
    homes: dict[int, list[str]] = {}
    keep = []
    for package in SUB_PACKAGES:
        if package == "niswarm.orchestrator":
            continue  # the facade: it re-exports the nouns of its sub-packages on purpose
        module = importlib.import_module(package)
        for name in module.__all__:
            value = getattr(module, name)
            keep.append(value)
            if not isinstance(value, (type, type(owner))) or name in SHARED:
                continue
            homes.setdefault(id(value), []).append(f"{package}.{name}")
    twice = [names for names in homes.values()
             if len({n.rsplit(".", 1)[0] for n in names}) > 1]
    assert not twice, twice


def test_every_public_name_resolves_and_is_public() -> None:
    for package in SUB_PACKAGES:
        module = importlib.import_module(package)
        for name in module.__all__:
            assert hasattr(module, name), f"{package}.{name}"


def test_master_exports_the_nouns_not_the_batch_machinery() -> None:
    import niswarm.orchestrator.master as master

    for machinery in ("NativeLoop", "RealBatch", "StepBatch", "callable_from_c", "BatchLibrary"):
        assert machinery not in master.__all__, machinery
    for noun in ("Execution", "SystemStructure", "SequentialAlgorithm", "JacobiAlgorithm", "Slave",
                 "ProxySlave", "SlaveProtocol", "Stage", "Observer", "StepEvent", "RunStatus", "StatusKind"):
        assert noun in master.__all__, noun


@pytest.mark.parametrize(("old", "new"), [
    ("niswarm.orchestrator.stages.remaining_topology", "niswarm.models.remaining_topology"),
    ("niswarm.orchestrator.stages.certify_remaining", "niswarm.orchestrator.scenario.certify_remaining"),
    ("niswarm.orchestrator.stages.planned_removals", "niswarm.orchestrator.scenario.planned_removals"),
    ("niswarm.orchestrator.master.certify_remaining", "niswarm.orchestrator.scenario.certify_remaining"),
    ("niswarm.orchestrator.master.remaining_topology", "niswarm.models.remaining_topology"),
    ("niswarm.orchestrator.master.signals_held", "niswarm.orchestrator.results.signals_held"),
    ("niswarm.orchestrator.master.BatchLibrary", "niswarm.orchestrator.master.native.BatchLibrary"),
])
def test_moved_names_still_work_with_a_deprecation_warning(old: str, new: str) -> None:
    def resolve(dotted: str) -> object:
        module, name = dotted.rsplit(".", 1)
        return getattr(importlib.import_module(module), name)

    with pytest.warns(DeprecationWarning, match="moved to"):
        value = resolve(old)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert value is resolve(new)


def test_with_plant_lives_in_the_scenario_layer() -> None:
    import niswarm.orchestrator as orchestrator
    from niswarm.orchestrator.scenario import with_plant

    assert orchestrator.with_plant is with_plant
    assert with_plant.__module__.startswith("niswarm.orchestrator.scenario")


def test_the_registry_latencies_sum_to_the_certificates_latency(tmp_path: Path) -> None:
    """Each Feature's latency_steps and the certificate's one sum (scenario.latency_steps)
    say the same, on every shipped scenario and on one with both latencies set."""
    from niswarm.orchestrator import load_scenario
    from niswarm.orchestrator.scenario import latency_steps
    from niswarm.orchestrator.stages import FEATURES

    scenarios = [load_scenario(p, allow_unstable=True).scenario for p in sorted((ROOT / "scenarios").glob("*.toml"))]
    both = scenarios[0].model_copy(update={
        "measurement": scenarios[0].measurement.model_copy(update={"delay_steps": 2}),
        "radio": scenarios[0].radio.model_copy(update={"downlink": scenarios[0].radio.downlink.model_copy(
            update={"delay_steps": 3})})})
    for sc in (*scenarios, both):
        assert sum(f.latency_steps(sc) for f in FEATURES) == latency_steps(sc), sc.name
    assert latency_steps(both) == 5
