"""The C loop's thread pool stops cleanly however soon after its start: an execution freed
straight after instantiation (a run stopped before its first point) used to hang — the worker
thread read the stop flag at its start gate and left without meeting the stopper at the
barrier (orchestrator/master/c/niswarm_batch.c, pool_main)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from run_helpers import SCENARIOS

_SCRIPT = textwrap.dedent("""
    import sys
    from pathlib import Path
    from niswarm.orchestrator import Execution, SystemStructure, build_scenario_fmus, load_scenario
    loaded = load_scenario(Path(sys.argv[1]))
    work = Path(sys.argv[2])
    fmus = build_scenario_fmus(loaded.scenario, work / "fmus")
    structure = SystemStructure.build(loaded, plant_fmus={k: b.path for k, b in fmus.plants.items()},
                                      controller_fmu=fmus.controller.path)
    freed = 0
    for i in range(int(sys.argv[3])):
        (w := work / f"w{i}").mkdir()
        ex = Execution(structure, workdir=w, threads=2)
        ex.instantiate()
        assert ex.threads == 2, ex.threads
        ex.free()  # at once: the worker thread may not have reached its gate yet
        freed += 1
    print("freed", freed)
""")


def test_an_execution_freed_right_after_instantiation_stops_its_threads(tmp_path: Path) -> None:
    rounds = 40  # the hang showed in about 1 of 2 rounds on a 2-core machine
    proc = subprocess.run([sys.executable, "-c", _SCRIPT, str(SCENARIOS / "exp1.toml"), str(tmp_path), str(rounds)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["freed", str(rounds)]
