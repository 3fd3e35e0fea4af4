"""Synthetic run directories for the viz tests (same contract as the orchestrator's results.npz).

Two groups ('alpha' with 3 agents around target T1, 'beta' with 2 agents around T2),
targets on circles, agents converging exponentially onto their formation slots. The
attitude tilts with the commanded acceleration, so the quadcopter variant has real q.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

H = 0.01  # sample step [s]
# A scenario name that would fetch "x" and set window.__pwned if a page failed to escape it.
HOSTILE_TITLE = 'synthetic <two groups> & co <img src=x onerror="window.__pwned=1">'



def synthetic_arrays(*, n: int = 4001, quadcopter: bool = True, seed: int = 7) -> dict[str, np.ndarray]:
    """Arrays of a plausible 5-agent, 2-group, 2-target run sampled every 10 ms."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.float64) * H
    agents = np.array(["cf1", "cf2", "cf3", "cf4", "cf5"])
    groups = np.array([0, 0, 0, 1, 1], dtype=np.int64)
    m = agents.shape[0]
    w = 2.0 * np.pi / 20.0  # one target lap in 20 s
    r = np.zeros((n, 2, 3))
    r[:, 0] = np.stack([-1.5 + 1.0 * np.cos(w * t), 1.0 * np.sin(w * t), np.full(n, 1.0)], axis=-1)
    r[:, 1] = np.stack([2.0 + 0.5 * t / t[-1], 0.8 * np.sin(w * t), 1.2 + 0.3 * np.sin(w * t)], axis=-1)
    c = r[:, groups, :]  # each agent's centre = its group's target
    h = np.zeros((n, m, 3))
    for i in range(m):
        members = np.flatnonzero(groups == groups[i])
        phase = 2.0 * np.pi * np.flatnonzero(members == i)[0] / members.shape[0] + 0.3 * w * t
        h[:, i, 0], h[:, i, 1] = 0.6 * np.cos(phase), 0.6 * np.sin(phase)
    e0 = rng.uniform(-1.5, 1.5, size=(m, 3))
    e0[:, 2] = rng.uniform(-1.0, -0.5, size=m)  # start below the slot (on the way up)
    decay = np.exp(-0.8 * t)[:, None, None] * (1.0 + 2.0 * t)[:, None, None]
    e = decay * e0[None]
    y = c + h + e
    vel = np.gradient(y, H, axis=0)
    u = np.gradient(vel, H, axis=0)
    xi = 3.0 * e
    arrays: dict[str, np.ndarray] = {
        "t": t, "agents": agents, "groups": groups, "group_names": np.array(["alpha", "beta"]),
        "targets": np.array(["T1", "T2"]), "y": y, "e": e, "xi": xi, "u": u, "r": r, "h": h, "c": c,
    }
    if quadcopter:
        arrays["q"] = _tilt_quaternions(u)
        arrays["thrust"] = np.repeat((0.033 * np.linalg.norm(u + [0.0, 0.0, 9.81], axis=-1) / 4.0)[..., None],
                                     4, axis=-1)
    return arrays


def _tilt_quaternions(u: np.ndarray) -> np.ndarray:
    """(n, m, 4) wxyz quaternions turning body +z onto the thrust direction u + g."""
    thrust = u + np.array([0.0, 0.0, 9.81])
    z = thrust / np.linalg.norm(thrust, axis=-1, keepdims=True)
    # half-way vector between e_z and z gives the shortest-arc quaternion
    half = z + np.array([0.0, 0.0, 1.0])
    half /= np.linalg.norm(half, axis=-1, keepdims=True)
    w = half[..., 2]
    xyz = np.cross(np.array([0.0, 0.0, 1.0]), half)
    return np.concatenate([w[..., None], xyz], axis=-1)


def write_synthetic_run(
    directory: Path, *, n: int = 4001, quadcopter: bool = True, name: str | None = HOSTILE_TITLE
) -> Path:
    """Write results.npz (and run.json) into ``directory``; return the directory."""
    directory.mkdir(parents=True, exist_ok=True)
    np.savez(directory / "results.npz", **synthetic_arrays(n=n, quadcopter=quadcopter))
    scenario = {} if name is None else {"name": name}
    (directory / "run.json").write_text(json.dumps({"scenario": scenario, "status": "completed"}), encoding="utf-8")
    return directory


@pytest.fixture(scope="module")
def quad_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic quadcopter run directory (with q and thrust)."""
    return write_synthetic_run(tmp_path_factory.mktemp("quad_run"))


@pytest.fixture(scope="module")
def di_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic double-integrator run directory (no q: level attitude)."""
    return write_synthetic_run(tmp_path_factory.mktemp("di_run"), quadcopter=False, name=None)
