"""niswarm.orchestrator.sweep: parameter studies and Monte Carlo runs on Dask distributed.

A sweep file (TOML, ``docs/sweep.md``) names a base scenario and axes over its fields;
:func:`load_sweep` validates it, :func:`iter_cases` makes its cases one by one
(deterministic per-case seeds; :func:`expand_cases` lists them), :func:`plan_sweep`
validates every case and builds each distinct FMU once, :func:`run_sweep` does that and
runs the cases on a Dask cluster (a LocalCluster by default), writing ``sweep.csv``,
``sweep.parquet`` and ``sweep.json``.  :func:`stability_map` and
:func:`write_sweep_plots` draw the results against the theory.

Dask distributed and pyarrow are optional (``pip install 'niswarm[sweep]'``); only
:func:`run_sweep` and the plots need them.
"""

from ._cases import Case, PathError, case_seed, expand_cases, iter_cases, set_path
from ._format import Axis, Combine, Distribution, Draw, Keep, Range, SeedMode, Spacing, SweepSpec
from ._load import MAX_FILE_BYTES, LoadedSweep, SweepError, case_count, load_sweep, loads_sweep
from ._plan import CaseProblems, CaseValidator, iter_validated, request_key, validate_cases
from ._plots import read_table, write_sweep_plots
from ._prepare import SweepPlan, plan_sweep
from ._runner import LOCAL_CLUSTER_CONFIG, SweepDependencyError, SweepResult, local_cluster, require_dask, run_sweep
from ._stability_map import StabilityMap, scenario_spectral_radius, stability_map
from ._table import RUN_DEPENDENT
from ._topology import TopologyDraw, random_topology
from ._worker import CaseStatus

__all__ = [
    "LOCAL_CLUSTER_CONFIG", "MAX_FILE_BYTES", "CaseProblems", "CaseValidator", "case_count", "iter_cases",
    "iter_validated",
    "RUN_DEPENDENT", "SweepPlan", "plan_sweep", "Axis", "Case", "CaseStatus", "Combine", "Distribution", "Draw", "Keep",
    "LoadedSweep", "PathError", "Range", "SeedMode", "Spacing", "StabilityMap",
    "SweepDependencyError", "SweepError", "SweepResult", "SweepSpec", "TopologyDraw", "case_seed",
    "expand_cases", "load_sweep", "loads_sweep", "local_cluster", "read_table", "request_key", "require_dask",
    "random_topology", "run_sweep", "scenario_spectral_radius", "set_path", "stability_map",
    "validate_cases",
    "write_sweep_plots",
]
