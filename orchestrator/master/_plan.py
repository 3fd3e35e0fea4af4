"""The step plan: the one place that decides how a run steps, and says every reason.

From what the run asks (a loop path, threads) and what its parts can do (each slave: in
process or not; each stage: a C kernel or not; the algorithm; the observers: blocks or
not; the loop library: compiled or not) :func:`plan_steps` picks

- the loop: :attr:`LoopPath.PYTHON` (the reference: the algorithm's phase methods),
  :attr:`LoopPath.C_POINT` (one C call per point) or :attr:`LoopPath.C_BLOCK` (many);
- the threads stepping the FMU instances (C paths only);

and lists every reason that ruled a faster choice out, not just the first
(``run.json``'s ``loop_path_reasons``).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["AUTO_THREADS_MIN_AGENTS", "LoopPath", "StepPlan", "plan_steps"]

# Threads by default (``threads=None``: one per core) from this many agents up.  Each
# point costs the thread pool one barrier (a futex wake-up, ~5-50 us when the other
# thread is parked, more on a loaded machine); a slice of m / 2 agents costs about
# m / 2 x 5 us per point, so two threads gain once a slice's work is several barrier costs:
# measured with the one-barrier pool on the 2-core machine (load 0.8-1.2, best of 5),
# 2 threads / 1 thread wall = 0.72 / 1.06-1.22 / 1.13 / 1.31-1.68 / 1.39 / 1.46-1.89 at
# N = 8 / 16 / 32 / 64 / 128 / 256 (benchmarks/README.md).  Below it the default is one
# thread.
AUTO_THREADS_MIN_AGENTS = 64


class LoopPath(enum.StrEnum):
    """Which step loop ran (``run.json``'s ``loop_path``).

    ``PYTHON`` is the reference: the algorithm's phase methods, one batched call per
    phase.  ``C_POINT`` makes one C call per communication point (the whole exchange and
    every doStep) and calls observers' ``on_step``; ``C_BLOCK`` runs many points per C call
    and gives observers :class:`BlockEvent` s (every observer has ``on_block``).  Both C
    paths are bit-identical to ``PYTHON`` (tests/test_loop_paths.py).
    """

    PYTHON = "python"
    C_POINT = "c-per-point"
    C_BLOCK = "c-block"


@dataclass(frozen=True, slots=True)
class StepPlan:
    """How a run steps: ``path`` and every reason for it (``reasons``), ``threads`` and why
    (``threads_reason``)."""

    path: LoopPath
    reasons: tuple[str, ...]
    threads: int
    threads_reason: str

    @property
    def reason(self) -> str:
        """Every reason in one line."""
        return "; ".join(self.reasons)


def _python_reasons(*, requested: LoopPath | None, out_of_process: Sequence[str],
                    compiled: bool, python_stages: Sequence[str], algorithm: str | None) -> list[str]:
    reasons = []
    if requested is LoopPath.PYTHON:
        reasons.append("requested")
    if out_of_process:
        reasons.append(f"out-of-process FMUs are called from Python ({', '.join(out_of_process)})")
    if not compiled:
        reasons.append("no C compiler: the batch loop is not compiled")
    reasons += [f"stage {name} has no C kernel" for name in python_stages]
    if algorithm is not None:
        reasons.append(f"algorithm {algorithm} runs in Python")
    return reasons


def _auto_threads(m: int, cores: int) -> tuple[int, str]:
    """The default threads (``requested_threads=None``) for m agents on ``cores`` cores."""
    if cores <= 1:
        return 1, "auto: one core available"
    if m < AUTO_THREADS_MIN_AGENTS:
        return 1, (f"auto: {m} agents < {AUTO_THREADS_MIN_AGENTS} (below that the pool's "
                   "barrier per point costs more than a slice's work gains)")
    n = min(cores, m)
    return n, f"auto: one per core ({cores}) from {AUTO_THREADS_MIN_AGENTS} agents up"


def plan_steps(*, requested: LoopPath | None, requested_threads: int | None, m: int,
               out_of_process: Sequence[str], compiled: bool, python_stages: Sequence[str],
               python_algorithm: str | None, every_observer_takes_blocks: bool,
               once_per_process: Sequence[str], cores: int = 1) -> StepPlan:
    """The step plan of a run.

    Args:
        requested: the loop asked for (None: the fastest possible).
        requested_threads: threads asked for (>= 1); None: one per core from
            :data:`AUTO_THREADS_MIN_AGENTS` agents up, else one.
        m: agents (at most one thread per agent).
        out_of_process: names of the FMU instances that run in a worker process.
        compiled: whether the C loop library is compiled.
        python_stages: names of the stages without a C kernel.
        python_algorithm: the algorithm's name when the C loop cannot run it, else None.
        every_observer_takes_blocks: whether every observer has ``on_block``.
        once_per_process: FMUs that declare ``canBeInstantiatedOnlyOncePerProcess``.
        cores: the CPUs this process may run on (for ``requested_threads=None``).
    """
    reasons = _python_reasons(requested=requested, out_of_process=out_of_process,
                              compiled=compiled, python_stages=python_stages,
                              algorithm=python_algorithm)
    if reasons:
        why = ("one thread requested" if requested_threads == 1
               else "the python path runs on one thread")
        return StepPlan(LoopPath.PYTHON, tuple(reasons), 1, why)
    if requested is LoopPath.C_POINT:
        path, reasons = LoopPath.C_POINT, ["requested"]
    elif not every_observer_takes_blocks:
        path, reasons = LoopPath.C_POINT, ["an observer needs every point (no on_block)"]
    else:
        path, reasons = LoopPath.C_BLOCK, ["every stage has a C kernel and every observer takes blocks"]
    if requested_threads == 1:
        return StepPlan(path, tuple(reasons), 1, "one thread requested")
    if requested_threads is None:
        n, why = _auto_threads(m, cores)
        if n == 1:
            return StepPlan(path, tuple(reasons), 1, why)
    if once_per_process:
        return StepPlan(path, tuple(reasons), 1,
                        f"refused: {', '.join(once_per_process)} declares canBeInstantiatedOnlyOncePerProcess")
    if requested_threads is not None:
        n = min(requested_threads, m)
        why = ("requested" if n == requested_threads
               else f"requested {requested_threads}, one per agent at most")
    return StepPlan(path, tuple(reasons), n, why)
