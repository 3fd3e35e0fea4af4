"""Pass one over a sweep's cases, before anything runs: validate every case (all problems
at once), note the FMUs each needs and build every distinct one once, and spool the
validated scenarios to disk, so the cases are validated once, on the client, and the
memory used does not grow with the number of cases beyond a few dozen bytes per case.

Per case the plan keeps its FMU set (an index into the distinct sets), its case hash
(32 bytes) and its certificate's spectral radius; its validated scenario record is
pickled into ``<out>/.plan.spool`` (zlib, ≈ 2 KB per case) and read back in case order
when the case is submitted.  What depends only on a case's table apart from its seed (the
verdict, the FMUs, the radius) is computed once per distinct table.
"""

from __future__ import annotations

import hashlib
import json
import math
import pickle
import zlib
from array import array
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from niswarm.fmus import FmuRequest, build_fmu
from niswarm.models import ImuKalmanPrediction, imu_kalman_model

from .. import scenario_requests
from ..scenario import EstimatorKind, Scenario
from ._cases import iter_cases
from ._load import LoadedSweep
from ._plan import CaseFmus, CaseProblems, CaseValidator, FmuStore, request_key, table_key
from ._stability_map import scenario_spectral_radius
from ._worker import FmuRef

__all__ = ["SweepPlan", "plan_sweep"]

_MEMO = 256
_FmuSet = tuple[tuple[str | None, str], ...]  # (plant kind, _ESTIMATOR or None: controller, key)
_ESTIMATOR = "estimator"  # the on-board estimator FMU (imu_kalman), not a scenario request
# what a build key stands for: a scenario request, or the imu_kalman FMU of that prediction
_Requests = dict[str, tuple[FmuRequest | ImuKalmanPrediction, int]]


@dataclass(slots=True)
class SweepPlan:
    """What pass one found, per case index.

    Attributes:
        count: number of cases.
        store: the built FMUs (``store.cases[i]``: case i's FMU references).
        hashes: 32 bytes per case: its case hash (table, FMU sha256s, ``divergence_m``).
        radius: the certificate's spectral radius per case (NaN: not computable).
        spool: the file holding every case's validated scenario record.
        offsets: where case i's record starts in ``spool`` (``count + 1`` entries).
    """

    count: int
    store: FmuStore
    hashes: bytearray
    radius: array
    spool: Path
    offsets: array

    def case_hash(self, index: int) -> str:
        """Case ``index``'s hash (hex)."""
        return self.hashes[32 * index:32 * index + 32].hex()

    def spectral_radius(self, index: int) -> float | None:
        value = self.radius[index]
        return None if math.isnan(value) else value

    def scenarios(self, start: int = 0) -> Iterator[Scenario]:
        """The validated scenario records from case ``start`` on, in case order."""
        with self.spool.open("rb") as handle:
            handle.seek(self.offsets[start])
            for index in range(start, self.count):
                size = self.offsets[index + 1] - self.offsets[index]
                yield pickle.loads(zlib.decompress(handle.read(size)))

    def discard(self) -> None:
        """Remove the spool file."""
        self.spool.unlink(missing_ok=True)


class _Memo(OrderedDict):
    """A small least-recently-used map (what one distinct table gives)."""

    def remember(self, key: str, value: Any) -> Any:
        self[key] = value
        if len(self) > _MEMO:
            self.popitem(last=False)
        return value


def _fmu_set(scenario: Scenario, requests: _Requests) -> _FmuSet:
    out = []
    fmi = scenario.simulation.fmi
    for request in scenario_requests(scenario):
        key = request_key(request, fmi)
        requests.setdefault(key, (request, fmi))
        out.append((request.plant.value if request.plant else None, key))
    if scenario.estimator.kind is EstimatorKind.IMU_KALMAN:  # built here, not per case
        prediction = scenario.estimator.prediction
        estimator = _ESTIMATOR if prediction is ImuKalmanPrediction.HELD else f"{_ESTIMATOR}-{prediction.value}"
        estimator = estimator if fmi == 2 else f"{estimator}-fmi{fmi}"
        requests.setdefault(estimator, (prediction, fmi))
        out.append((_ESTIMATOR, estimator))
    return tuple(out)


def plan_sweep(loaded: LoadedSweep, out: Path) -> SweepPlan:
    """Validate, note and spool every case, then build the FMUs (``out/fmus/<key>/``; an
    identical FMU already there is reused, e.g. on ``--resume``).

    Raises:
        SweepError: every problem of every case at once (nothing is built then).
        niswarm.fmus.FmuBuildError: when a build fails.
    """
    problems, validate = CaseProblems(loaded), CaseValidator(loaded)
    requests: _Requests = {}
    sets: dict[_FmuSet, int] = {}
    memo = _Memo()
    set_of, radius, offsets = array("i"), array("d"), array("q", [0])
    digests: list[bytes] = []
    spool = out / ".plan.spool"
    with spool.open("wb") as handle:
        for case in iter_cases(loaded):
            key = table_key(case)
            found, errors = validate.validate(case, key)
            for path, message in errors:
                problems.add(case, path, message)
            if found is None or problems:
                continue  # once a problem is found, only problems are collected
            known = memo.get(key)
            if known is None:
                rho = scenario_spectral_radius(found.scenario)
                known = memo.remember(key, (sets.setdefault(_fmu_set(found.scenario, requests),
                                                              len(sets)),
                                            math.nan if rho is None else rho))
            set_of.append(known[0])
            radius.append(known[1])
            digests.append(hashlib.sha256(json.dumps(case.scenario, sort_keys=True,
                                                     default=str).encode()).digest())
            handle.write(zlib.compress(pickle.dumps(found.scenario, pickle.HIGHEST_PROTOCOL), 1))
            offsets.append(handle.tell())
    if problems:
        spool.unlink(missing_ok=True)
        problems.raise_if_any()
    store = _build(requests, sets, set_of, out / "fmus")
    hashes = bytearray()
    for index, digest in enumerate(digests):
        fmus = store.cases[index]
        text = f"{digest.hex()} {' '.join(fmus.shas)} {loaded.spec.divergence_m!r}"
        hashes += hashlib.sha256(text.encode()).digest()
    return SweepPlan(len(set_of), store, hashes, radius, spool, offsets)


def _build(requests: _Requests, sets: dict[_FmuSet, int], set_of: array, fmu_dir: Path) -> FmuStore:
    built = {key: (build_fmu(imu_kalman_model(r), fmu_dir / key, fmi=fmi)
                   if isinstance(r, ImuKalmanPrediction) else
                   build_fmu(r.model, fmu_dir / key[:16], integration_step=r.integration_step, fmi=fmi))
             for key, (r, fmi) in requests.items()}
    refs = {key: FmuRef(b.sha256, b.path.name, b.model_name) for key, b in built.items()}
    distinct = [CaseFmus(next((refs[k] for kind, k in fs if kind is None), None),
                         tuple((kind, refs[k]) for kind, k in fs if kind not in (None, _ESTIMATOR)),
                         next((refs[k] for kind, k in fs if kind == _ESTIMATOR), None))
                for fs in sorted(sets, key=sets.__getitem__)]
    return FmuStore(tuple(distinct[i] for i in set_of), {b.sha256: b.path for b in built.values()})
