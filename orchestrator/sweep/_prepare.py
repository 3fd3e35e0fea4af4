"""Pass one over a sweep's cases, before anything runs: validate every case (all problems
at once), note the FMUs each needs and build every distinct one once, and spool the
validated scenarios to disk, so the cases are validated once, on the client, and the
memory used does not grow with the number of cases beyond a few dozen bytes per case.

Per case the plan keeps its FMU set (an index into the distinct sets), its case hash
(32 bytes) and its certificate's spectral radius; its validated scenario record is
pickled into ``<out>/.plan.spool`` (zlib, ≈ 2 KB per case) and read back in case order
when the case is submitted.  What depends only on a case's table apart from its seed (the
verdict, the FMUs, the radius) is computed once per distinct table, and what distinct
tables share (the SNI test of one N(s), the Assumptions of one graph, the radius of one
system) once per plan (a :class:`~niswarm.models.TheoryMemo` made here and passed down).
"""

from __future__ import annotations

import hashlib
import json
import math
import pickle
import zlib
from array import array
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from niswarm.fmus import BuiltFmu, FmuRequest, build_fmu
from niswarm.models import ImuKalmanPrediction, TheoryMemo

from .. import build_estimator_fmu, ekf_sizes, scenario_requests
from ..scenario import EstimatorKind, Scenario
from ._cases import iter_cases
from ._load import LoadedSweep
from ._plan import CaseFmus, CaseProblems, CaseValidator, FmuStore, request_key, table_key
from ._stability_map import scenario_spectral_radius
from ._worker import FmuRef

__all__ = ["SweepPlan", "plan_sweep"]

_FmuSet = tuple[tuple[str | None, str], ...]  # (plant kind, _ESTIMATOR or None: controller, key)
_ESTIMATOR = "estimator"  # the on-board estimator FMU (imu_kalman, cf_ekf), not a scenario request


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


def _fmu_set(scenario: Scenario, requests: dict[str, tuple[FmuRequest | Scenario, int]]) -> _FmuSet:
    """The case's FMUs as (plant kind, ``_ESTIMATOR`` or None: the controller; key); each
    new key's build input noted in ``requests``: an :class:`FmuRequest`, or for the
    on-board estimator the first scenario that needs it (``build_estimator_fmu`` builds
    it the way a run would: ``imu_kalman`` or ``imu_kalman_interval`` per
    ``estimator.prediction``, or the ``crazyflie-ekf`` FMU sized per ``[lps]``)."""
    out = []
    fmi = scenario.simulation.fmi
    for request in scenario_requests(scenario):
        key = request_key(request, fmi)
        requests.setdefault(key, (request, fmi))
        out.append((request.plant.value if request.plant else None, key))
    kind = scenario.estimator.kind
    if kind in (EstimatorKind.IMU_KALMAN, EstimatorKind.CRAZYFLIE_EKF):  # built here, not per case
        key = _ESTIMATOR if kind is EstimatorKind.IMU_KALMAN else "{}-ekf-m{}-a{}".format(
            _ESTIMATOR, *ekf_sizes(scenario))
        prediction = scenario.estimator.prediction  # imu-kalman: one FMU per prediction rule
        key = key if prediction is ImuKalmanPrediction.HELD else f"{key}-{prediction.value}"
        key = key if fmi == 2 else f"{key}-fmi{fmi}"
        requests.setdefault(key, (scenario, fmi))
        out.append((_ESTIMATOR, key))
    return tuple(out)


def plan_sweep(loaded: LoadedSweep, out: Path) -> SweepPlan:
    """Validate, note and spool every case, then build the FMUs (``out/fmus/<key>/``; an
    identical FMU already there is reused, e.g. on ``--resume``).

    Raises:
        SweepError: every problem of every case at once (nothing is built then).
        niswarm.fmus.FmuBuildError: when a build fails.
    """
    memo = TheoryMemo()  # the theory the cases share (one graph, one N(s), ...), this plan's only
    problems, validate = CaseProblems(loaded), CaseValidator(loaded, memo)
    requests: dict[str, tuple[FmuRequest | Scenario, int]] = {}
    sets: dict[_FmuSet, int] = {}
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
            known = validate.derived(key)  # what the table gives apart from its seed
            if known is None:
                rho = scenario_spectral_radius(found.scenario, memo)
                known = validate.remember(key, (sets.setdefault(_fmu_set(found.scenario, requests),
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


def _built_estimator(scenario: Scenario, out_dir: Path) -> BuiltFmu:
    built = build_estimator_fmu(scenario, out_dir)
    if built is None:  # _fmu_set notes only scenarios with an estimator
        raise ValueError(f"scenario {scenario.name!r} has no on-board estimator to build")
    return built


def _build(requests: dict[str, tuple[FmuRequest | Scenario, int]], sets: dict[_FmuSet, int], set_of: array,
           fmu_dir: Path) -> FmuStore:
    built = {key: (_built_estimator(r, fmu_dir / key) if isinstance(r, Scenario) else
                   build_fmu(r.model, fmu_dir / key[:16], integration_step=r.integration_step, fmi=fmi))
             for key, (r, fmi) in requests.items()}
    refs = {key: FmuRef(b.sha256, b.path.name, b.model_name) for key, b in built.items()}
    distinct = [CaseFmus(next((refs[k] for kind, k in fs if kind is None), None),
                         tuple((kind, refs[k]) for kind, k in fs if kind not in (None, _ESTIMATOR)),
                         next((refs[k] for kind, k in fs if kind == _ESTIMATOR), None))
                for fs in sorted(sets, key=sets.__getitem__)]
    return FmuStore(tuple(distinct[i] for i in set_of), {b.sha256: b.path for b in built.values()})
