"""One run's time series: the :class:`Recording` record and the ``results.npz`` reader.

The recorder of a run produces a :class:`Recording` in memory; the writer stores it as
``results.npz``; :func:`load_recording` reads it back, validated.  This is the one
results contract: the writer, :class:`~niswarm.orchestrator.results.Results` and
``niswarm.viz`` all use it.

The file contract (numpy ``.npz``, read with ``allow_pickle=False``):

- ``t``: (n,) float64 sample times [s], strictly increasing
- ``agents``: (m,) str agent names; ``groups``: (m,) int64 group index per agent
- ``group_names``: (p,) str; ``targets``: (τ,) str
- ``y``, ``e``, ``xi``, ``h``, ``c``: (n, m, 3) positions, tracking errors,
  controller inputs ξ, formation offsets and assigned formation centres [m]
- ``u``: (n, m, 3) acceleration commands [m/s²]; ``r``: (n, τ, 3) target positions [m]
- optional ``q``: (n, m, 4) attitude quaternions (w, x, y, z); absent ⇒ level
- optional ``thrust``: (n, m, 4) rotor thrusts [N]
- optional ``failed_at``: (m,) failure time of each agent [s], NaN for an agent that does
  not fail (runs with ``[[failures]]``)

``DIR/run.json`` is read only for ``scenario.name`` (a title) when present.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["RecordingError", "Recording", "load_recording"]

_AGENT_FIELDS = ("y", "e", "xi", "u", "h", "c")


class RecordingError(ValueError):
    """A results directory or ``results.npz`` that breaks the file contract."""


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: compare fields explicitly
class Recording:
    """One run's results; every array is read-only.

    ``source`` is the run directory it was read from (None for a recording in memory);
    ``title`` the scenario name.
    t: (n,) [s]; y, e, xi, h, c: (n, m, 3) [m]; u: (n, m, 3) [m/s²]; r: (n, τ, 3) [m];
    q: (n, m, 4) unit quaternions (w, x, y, z) or None (level flight);
    thrust: (n, m, 4) [N] or None.
    failed_at: (m,) failure time per agent [s] (NaN: it does not fail), or None.
    """

    source: Path | None
    title: str
    t: NDArray[np.float64]
    agents: tuple[str, ...]
    groups: NDArray[np.int64]
    group_names: tuple[str, ...]
    targets: tuple[str, ...]
    y: NDArray[np.float64]
    e: NDArray[np.float64]
    xi: NDArray[np.float64]
    u: NDArray[np.float64]
    r: NDArray[np.float64]
    h: NDArray[np.float64]
    c: NDArray[np.float64]
    q: NDArray[np.float64] | None = None
    thrust: NDArray[np.float64] | None = None
    failed_at: NDArray[np.float64] | None = None

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def m(self) -> int:
        """Number of agents."""
        return len(self.agents)

    @property
    def has_attitude(self) -> bool:
        """Whether any attitude differs from level (q given and not all (1, 0, 0, 0))."""
        return self.q is not None and not bool(np.all(self.q == np.array([1.0, 0.0, 0.0, 0.0])))

    def ground_view(self) -> NDArray[np.float64]:
        """(n, m, 3) positions as a replay shows them [m]: ``y``, with a failed agent's z
        clipped at the ground (z = 0) from its failure on (the simulation has no ground,
        so the recorded ``y`` of a fallen agent keeps falling; ``docs/realism.md``)."""
        if self.failed_at is None or not np.isfinite(self.failed_at).any():
            return self.y
        out = np.array(self.y)
        for i in np.flatnonzero(np.isfinite(self.failed_at)):
            after = self.t >= self.failed_at[i]
            out[after, i, 2] = np.maximum(out[after, i, 2], 0.0)
        out.setflags(write=False)
        return out

    def group_members(self, g: int) -> NDArray[np.int64]:
        """Indices of the agents in group ``g``, ascending."""
        return np.flatnonzero(self.groups == g)

    def group_centres(self) -> NDArray[np.float64]:
        """(n, p, 3) formation centre of each group [m] (``c`` of its first agent)."""
        first = [int(self.group_members(g)[0]) for g in range(len(self.group_names))]
        return self.c[:, first, :]


def _str_array(data: np.lib.npyio.NpzFile, key: str, where: Path) -> tuple[str, ...]:
    arr = data[key]
    if arr.ndim != 1 or arr.dtype.kind != "U":
        raise RecordingError(
            f"'{key}' in {where} must be a 1-d numpy unicode array (got dtype {arr.dtype}, shape {arr.shape})"
        )
    return tuple(str(s) for s in arr)


def _float_array(
    data: np.lib.npyio.NpzFile, key: str, shape: tuple[int, ...], where: Path
) -> NDArray[np.float64]:
    arr = np.asarray(data[key])
    if arr.shape != shape:
        raise RecordingError(f"'{key}' in {where} must have shape {shape} (got {arr.shape})")
    if arr.dtype.kind not in "fiu":
        raise RecordingError(f"'{key}' in {where} must be numeric (got dtype {arr.dtype})")
    out = np.array(arr, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        bad = int(np.argwhere(~np.isfinite(out))[0][0])
        raise RecordingError(f"'{key}' in {where} must be finite (first bad sample index {bad})")
    out.setflags(write=False)
    return out


def _check_time(t: NDArray[np.float64], where: Path) -> None:
    if t.shape[0] < 2:
        raise RecordingError(f"'t' in {where} must hold at least 2 samples (got {t.shape[0]})")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        k = int(np.flatnonzero(steps <= 0.0)[0])
        raise RecordingError(
            f"'t' in {where} must be strictly increasing (t[{k}] = {t[k]!r}, t[{k + 1}] = {t[k + 1]!r})"
        )


def _load_groups(data: np.lib.npyio.NpzFile, m: int, p: int, where: Path) -> NDArray[np.int64]:
    groups = np.asarray(data["groups"])
    if groups.shape != (m,) or groups.dtype.kind not in "iu":
        raise RecordingError(
            f"'groups' in {where} must be an integer array of shape ({m},) (got {groups.dtype}, {groups.shape})"
        )
    groups = groups.astype(np.int64)
    if np.any(groups < 0) or np.any(groups >= p):
        raise RecordingError(f"'groups' in {where} must index 'group_names' (0..{p - 1}; got {groups.tolist()})")
    empty = sorted(set(range(p)) - set(groups.tolist()))
    if empty:
        raise RecordingError(f"every group in {where} needs an agent (group {empty[0]} has none)")
    groups.setflags(write=False)
    return groups


def _failure_times(data: np.lib.npyio.NpzFile, m: int, where: Path) -> NDArray[np.float64]:
    arr = np.asarray(data["failed_at"])
    if arr.shape != (m,) or arr.dtype.kind != "f" or np.isinf(arr).any():
        raise RecordingError(f"'failed_at' in {where} must be ({m},) floats, finite or NaN "
                             f"(got {arr.dtype}, {arr.shape})")
    out = np.array(arr, dtype=np.float64)
    out.setflags(write=False)
    return out


def _load_quaternions(q: NDArray[np.float64], where: Path) -> NDArray[np.float64]:
    norms = np.linalg.norm(q, axis=-1)
    if np.any(norms < 1e-9):
        raise RecordingError(f"'q' in {where} must hold nonzero quaternions (w, x, y, z)")
    out = q / norms[..., None]
    out.setflags(write=False)
    return out


def _title(directory: Path) -> str:
    run_json = directory / "run.json"
    if run_json.is_file():
        try:
            meta = json.loads(run_json.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            meta = {}
        scenario = meta.get("scenario") if isinstance(meta, dict) else None
        name = scenario.get("name") if isinstance(scenario, dict) else None
        if isinstance(name, str) and name:
            return name
    return directory.resolve().name


def load_recording(directory: Path | str) -> Recording:
    """Read ``directory/results.npz`` (and the scenario name from ``run.json``).

    Raises RecordingError (a ValueError) naming the field and file on any contract
    breach, FileNotFoundError when ``results.npz`` is missing.
    """
    directory = Path(directory)
    path = directory / "results.npz"
    if not path.is_file():
        raise FileNotFoundError(f"no results.npz in {directory}")
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise RecordingError(f"{path}: not a readable results.npz ({exc})") from exc
    with archive as data:
        required = ("t", "agents", "groups", "group_names", "targets", *_AGENT_FIELDS, "r")
        missing = [k for k in required if k not in data.files]
        if missing:
            raise RecordingError(f"{path} lacks required field(s) {missing}")
        agents = _str_array(data, "agents", path)
        group_names = _str_array(data, "group_names", path)
        targets = _str_array(data, "targets", path)
        t = np.asarray(data["t"])
        if t.ndim != 1:
            raise RecordingError(f"'t' in {path} must be 1-d (got shape {t.shape})")
        n, m, tau = t.shape[0], len(agents), len(targets)
        t = _float_array(data, "t", (n,), path)
        _check_time(t, path)
        if m == 0:
            raise RecordingError(f"'agents' in {path} must name at least one agent")
        fields = {k: _float_array(data, k, (n, m, 3), path) for k in _AGENT_FIELDS}
        r = _float_array(data, "r", (n, tau, 3), path)
        groups = _load_groups(data, m, len(group_names), path)
        q = _load_quaternions(_float_array(data, "q", (n, m, 4), path), path) if "q" in data.files else None
        thrust = _float_array(data, "thrust", (n, m, 4), path) if "thrust" in data.files else None
        failed_at = _failure_times(data, m, path) if "failed_at" in data.files else None
    return Recording(
        source=directory,
        title=_title(directory),
        t=t,
        agents=agents,
        groups=groups,
        group_names=group_names,
        targets=targets,
        r=r,
        q=q,
        thrust=thrust,
        failed_at=failed_at,
        **fields,
    )


