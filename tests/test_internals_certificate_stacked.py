"""Internals: the certificate's per-eigenvalue spectral radii in stacked eigvals calls
(issue 22 item 2) are exactly the one-matrix-per-call values: real and complex modes mixed,
across a chunk boundary, for the double integrator's loop, its delayed loop and an agent
model's loop, and in a certificate's modes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from niswarm.models import TransferFunction, quadcopter_agent
from niswarm.models._agent_loop import agent_mode_matrices, agent_mode_matrix, agent_state_space
from niswarm.models._stability import (
    _STACK,
    _delayed_mode_matrix,
    delayed_spectral_radius,
    mode_radii,
    mode_spectral_radius,
    sampled_mode_matrices,
    sampled_mode_matrix,
    siso_state_space,
)
from niswarm.models._tf import discretise_zoh
from niswarm.orchestrator import load_scenario
from niswarm.orchestrator.scenario import certify, scenario_controller

ROOT = Path(__file__).resolve().parents[1]

N = TransferFunction([-1.0, -1.0], [1.0, 10.0])  # N(s) = -(s+1)/(s+10), exp1's
SIGMA, STEP = 20.0, 0.01


def _eigenvalues() -> list[complex | float]:
    rng = np.random.default_rng(5)
    real = rng.uniform(0.01, 5.0, _STACK + 37).tolist()  # past one chunk
    cplx = (rng.uniform(0.01, 5.0, 40) + 1j * rng.uniform(-2.0, 2.0, 40)).tolist()
    out: list[complex | float] = real + cplx
    rng.shuffle(out)
    return out


def _one_by_one(build, eigenvalues) -> list[float]:  # noqa: ANN001
    return [float(np.max(np.abs(np.linalg.eigvals(build(v))))) for v in eigenvalues]


def test_stacked_radii_are_the_one_call_radii() -> None:
    ss = siso_state_space(N)
    Ad, Bd = discretise_zoh(ss, STEP)
    lam = _eigenvalues()
    builders = [lambda v: sampled_mode_matrix(ss, SIGMA, v, STEP, Ad, Bd),
                lambda v: _delayed_mode_matrix(ss, SIGMA, v, STEP, Ad, Bd, 3)]
    plant = agent_state_space(quadcopter_agent().horizontal)
    zoh = discretise_zoh(plant, STEP)
    builders.append(lambda v: agent_mode_matrix(plant, ss, sigma=SIGMA, eigenvalue=v, step=STEP,
                                                agent_zoh=zoh, controller_zoh=(Ad, Bd)))
    stacks = [lambda v: sampled_mode_matrices(ss, SIGMA, v, STEP, Ad, Bd),
              lambda v: sampled_mode_matrices(ss, SIGMA, v, STEP, Ad, Bd, 3),
              lambda v: agent_mode_matrices(plant, ss, sigma=SIGMA, eigenvalues=v, step=STEP,
                                            agent_zoh=zoh, controller_zoh=(Ad, Bd))]
    real = sorted(v for v in lam if isinstance(v, float))  # whole real chunks: the stacked builders
    for build, stack in zip(builders, stacks):
        assert mode_radii(build, lam).tolist() == _one_by_one(build, lam)
        assert mode_radii(build, lam, stack).tolist() == _one_by_one(build, lam)
        assert mode_radii(build, real, stack).tolist() == _one_by_one(build, real)
        assert np.array_equal(stack(np.array(real[:50])), np.stack([build(v) for v in real[:50]]))
    assert delayed_spectral_radius(ss, sigma=SIGMA, eigenvalues=np.array(lam), step=STEP,
                                   delay_steps=3) == max(_one_by_one(builders[1], lam))


def test_a_certificates_modes_keep_their_radii() -> None:
    loaded = load_scenario(ROOT / "scenarios" / "exp2.toml")
    sc = loaded.scenario
    cert = certify(sc, figures=False)
    ss = siso_state_space(scenario_controller(sc))
    step = sc.simulation.communication_step
    Ad, Bd = discretise_zoh(ss, step)
    modes = [m for g in cert.groups for m in g.modes]
    assert len(modes) == len(sc.agents)  # one mode per agent: the groups' L_ii together
    assert [m.spectral_radius for m in modes] == [
        mode_spectral_radius(ss, sigma=sc.controller.sigma, eigenvalue=m.eigenvalue, step=step, Ad=Ad, Bd=Bd)
        for m in modes]
