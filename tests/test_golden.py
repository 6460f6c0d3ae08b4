"""The paper scenario's motion, pinned bit for bit.

The digests below are of the series (t, x, y, phi, cmd_left, cmd_right,
wheel_left, wheel_right) of ``scenarios/paper.toml`` (45 s) on each plant, as
float64 little-endian bytes, recorded before the controller seam was built
(the paper's controllers welded into the loop) and unchanged by it. A change
to any kernel, the loop or the plants that moves a single bit fails here:
if it is meant to (a new default, a fixed bug), say so in CHANGELOG.md and
record the new digest. A new MuJoCo release or another CPU architecture may
also move the MuJoCo digest (its arithmetic, not ours).
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from conftest import SCENARIOS

from formation_mj.scenario import load_scenario
from formation_mj.tools.pipeline import run

DIGESTS = {
    "mujoco": "93ac7a092e0aabc84782660bf885e6b83762f41e685eb59dc90d7b0a9e78dcc6",
    "kinematic": "96eddcc71b2abd90efd39c9b765e6d6d0cb0a95ef74144422765f3347db56661",
}
COLUMNS = ("x", "y", "phi", "cmd_left", "cmd_right", "wheel_left", "wheel_right")


@pytest.mark.parametrize("plant", sorted(DIGESTS))
def test_the_paper_runs_bit_for_bit_as_before(plant: str) -> None:
    res = run(load_scenario(SCENARIOS / "paper.toml", plant=plant))
    rec = res.record.trimmed()
    assert rec.steps == 4500
    h = hashlib.sha256(np.ascontiguousarray(rec.t, dtype="<f8").tobytes())
    for col in COLUMNS:
        h.update(np.ascontiguousarray(rec.series[col], dtype="<f8").tobytes())
    assert h.hexdigest() == DIGESTS[plant]
