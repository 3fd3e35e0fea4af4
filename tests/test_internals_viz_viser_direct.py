"""The viser replay's frames recorded straight into viser's serializer give the very page
the scene handles' setters give (issue 13: the setters were ≈ 80 % of the replay's time).

The setters' path (``pose_frame`` per frame, what the live viewer runs) is the reference;
the direct path must match it byte for byte (the page embeds the zstd-compressed
recording, so any difference in a message, a value, the order or a skipped update shows).
Cases: quadcopters (attitude), double integrators (level, no orientation messages), a run
shorter than the trail (colours never settle), agents that stop dead (points unchanged:
the update skipped) and targets that never move (no position messages after the first).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from viz_fixtures import synthetic_arrays

from niswarm.viz import load_recording
from niswarm.viz._viser_replay import viser_html


def _run(tmp_path: Path, *, n: int, quadcopter: bool, freeze_after: int | None = None) -> Path:
    arrays = synthetic_arrays(n=n, quadcopter=quadcopter)
    if freeze_after is not None:  # agents and targets stop: later frames repeat exactly
        for key in ("y", "r", "c", "e", "h") + (("q",) if quadcopter else ()):
            arrays[key][freeze_after:] = arrays[key][freeze_after]
    np.savez(tmp_path / "results.npz", **arrays)
    return tmp_path


@pytest.mark.parametrize(("n", "quadcopter", "freeze_after", "fps"), [
    (1201, True, None, 20.0),    # 12 s, attitude
    (1201, False, 400, 20.0),    # level drones, standing still from 4 s
    (151, True, None, 30.0),     # 1.5 s: shorter than the 3 s trail
    (2, False, None, 50.0),      # two samples: frame 0 and the end
])
def test_direct_frames_equal_the_setters(tmp_path: Path, n: int, quadcopter: bool, freeze_after: int | None,
                                         fps: float) -> None:
    recording = load_recording(_run(tmp_path, n=n, quadcopter=quadcopter, freeze_after=freeze_after))
    reference = viser_html(recording, fps=fps, _setters=True)
    assert viser_html(recording, fps=fps) == reference
