"""``metrics.json`` and ``timeseries.parquet``: the run's tables."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.simulation import Record

#: timeseries.parquet columns besides t and robot, from Record.series.
TIMESERIES_COLUMNS: tuple[str, ...] = (
    "x", "y", "phi", "ref_x", "ref_y", "ref_phi", "cmd_left", "cmd_right",
    "wheel_left", "wheel_right", "k1", "k2", "k3", "kp", "dw_oac", "dw_vac",
    "tracking_error", "d_to", "d_tv",
)


def write_metrics(path: Path, metrics: dict[str, Any]) -> None:
    """Write metrics as sorted, indented JSON (stable text)."""
    path.write_text(json.dumps(metrics, indent=2, sort_keys=True, allow_nan=False) + "\n")


def timeseries_table(rec: Record, robot_names: tuple[str, ...]) -> Any:
    """Long-format pyarrow Table: one row per robot per control step.

    Columns: ``t`` [s], ``robot``, ``x``, ``y`` [m], ``phi`` [rad], ``ref_*``,
    ``cmd_left``/``cmd_right`` (commands after saturation) and
    ``wheel_left``/``wheel_right`` (actual) [rad/s], ``k1``-``k3``, ``kp``,
    ``dw_oac``/``dw_vac`` [rad/s], ``tracking_error``/``d_to``/``d_tv`` [m],
    ``saturated`` and ``mode`` ("formation", "convoy" or "ramp").
    """
    import pyarrow as pa

    r = rec.trimmed()
    steps, n = r.steps, len(robot_names)
    # Mode labels by index (0 formation, 1 ramp, 2 convoy), the string column
    # taken from them: numpy strings would be converted to Arrow one by one.
    mode = np.where(r.convoy <= 0.0, 0, np.where(r.convoy >= 1.0, 2, 1)).astype(np.int8)
    cols: dict[str, Any] = {
        "t": pa.array(np.repeat(r.t, n)),
        "robot": pa.DictionaryArray.from_arrays(
            pa.array(np.tile(np.arange(n, dtype=np.int32), steps)), pa.array(robot_names)),
    }
    for name in TIMESERIES_COLUMNS:
        cols[name] = pa.array(r.series[name].reshape(-1))
    cols["saturated"] = pa.array(r.saturated.reshape(-1))
    cols["mode"] = pa.array(["formation", "ramp", "convoy"]).take(np.repeat(mode, n))
    return pa.table(cols)


def write_timeseries(path: Path, rec: Record, robot_names: tuple[str, ...]) -> None:
    """Write ``timeseries.parquet`` (zstd, no wall-clock metadata)."""
    import pyarrow.parquet as pq

    pq.write_table(timeseries_table(rec, robot_names), path, compression="zstd")

