"""A third-party controller FMU (pythonfmu, built here) replaces ours via the port mapping."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
from run_helpers import SCENARIOS

from niswarm.orchestrator import PlantKind, load_scenario, run_scenario

pythonfmu = pytest.importorskip("pythonfmu")

# An independent implementation of sigma * N(s), N(s) = -(s + 1)/(s + 10) = -1 + 9/(s + 10),
# per axis: x' = -10 x + in, out = sigma (9 x - in); x advanced exactly with `in` held.
_SLAVE = textwrap.dedent('''
    import math
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

    class ThirdPartySNI(Fmi2Slave):
        author = "niswarm tests"
        description = "sigma * -(s+1)/(s+10) on three axes"

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.sigma = 20.0
            self.state = [0.0, 0.0, 0.0]
            self.inp = [0.0, 0.0, 0.0]
            self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable,
                                        getter=lambda: self.sigma,
                                        setter=lambda v: setattr(self, "sigma", v)))
            for k, ax in enumerate("xyz"):
                self.register_variable(Real(f"in_{ax}", causality=Fmi2Causality.input,
                                            getter=lambda k=k: self.inp[k],
                                            setter=lambda v, k=k: self.inp.__setitem__(k, v)))
                self.register_variable(Real(f"out_{ax}", causality=Fmi2Causality.output,
                                            getter=lambda k=k: self.sigma * (9.0 * self.state[k] - self.inp[k])))

        def do_step(self, current_time, step_size):
            a = math.exp(-10.0 * step_size)
            for k in range(3):
                self.state[k] = a * self.state[k] + (1.0 - a) / 10.0 * self.inp[k]
            return True
''')


@pytest.fixture(scope="module")
def third_party_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pythonfmu.builder import FmuBuilder

    work = tmp_path_factory.mktemp("pythonfmu")
    script = work / "thirdpartysni.py"
    script.write_text(_SLAVE)
    return Path(FmuBuilder.build_FMU(script, dest=work))


def test_third_party_controller_agrees_with_ours(tmp_path: Path, third_party_fmu: Path) -> None:
    base = (SCENARIOS / "exp1.toml").read_text()
    ports = ", ".join([f'"xi.{a}" = "in_{a}"' for a in "xyz"] + [f'"u.{a}" = "out_{a}"' for a in "xyz"])
    text = base.replace("[plant]", f'[controller.fmu]\npath = "{third_party_fmu}"\n'
                                   f"ports = {{ {ports} }}\nparameters = {{ gain = 20.0 }}\n\n[plant]")
    path = tmp_path / "third-party.toml"
    path.write_text(text)
    ours = run_scenario(load_scenario(SCENARIOS / "exp1.toml"), out_dir=tmp_path / "ours",
                        plant=PlantKind.DOUBLE_INTEGRATOR, progress=False)
    theirs = run_scenario(load_scenario(path), out_dir=tmp_path / "theirs",
                          plant=PlantKind.DOUBLE_INTEGRATOR, progress=False)
    assert str(theirs.status) == "completed"
    a, b = np.load(ours.out_dir / "results.npz"), np.load(theirs.out_dir / "results.npz")
    # both discretise the controller exactly with xi held: only round-off differs
    assert np.abs(a["y"] - b["y"]).max() < 1e-6
    assert np.abs(a["u"] - b["u"]).max() < 1e-6
