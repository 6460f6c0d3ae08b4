"""``metrics.json`` and ``timeseries.parquet``: the run's tables, as sinks.

``timeseries.parquet`` is long format, one row per robot per control step:
``t`` [s], ``robot``, the record's columns
(:attr:`formation_mj.simulation.record.Record.columns`: pose, reference,
commanded and actual wheel speeds, tracking error, gaps, then the
controller's declared signals), ``saturated`` and ``mode`` (the controller's
mode label). Written with zstd and no wall-clock metadata, so the same run
gives the same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.simulation import Record
from formation_mj.sinks import FileSink


def write_metrics(path: Path, metrics: dict[str, Any]) -> None:
    """Write metrics as sorted, indented JSON (stable text)."""
    path.write_text(json.dumps(metrics, indent=2, sort_keys=True, allow_nan=False) + "\n")


def timeseries_table(rec: Record, robot_names: tuple[str, ...]) -> Any:
    """Long-format pyarrow Table: one row per robot per control step (module docstring)."""
    import pyarrow as pa

    r = rec.trimmed()
    steps, n = r.steps, len(robot_names)
    cols: dict[str, Any] = {
        "t": pa.array(np.repeat(r.t, n)),
        "robot": pa.DictionaryArray.from_arrays(
            pa.array(np.tile(np.arange(n, dtype=np.int32), steps)), pa.array(robot_names)),
    }
    for name in r.columns:
        cols[name] = pa.array(r.series[name].reshape(-1))
    cols["saturated"] = pa.array(r.saturated.reshape(-1))
    # The string column taken from the labels by index: numpy strings would be
    # converted to Arrow one by one.
    cols["mode"] = pa.array(list(r.modes)).take(np.repeat(r.mode.astype(np.int64), n))
    return pa.table(cols)


def write_timeseries(path: Path, rec: Record, robot_names: tuple[str, ...]) -> None:
    """Write ``timeseries.parquet`` (zstd, no wall-clock metadata)."""
    import pyarrow.parquet as pq

    pq.write_table(timeseries_table(rec, robot_names), path, compression="zstd")


class MetricsSink(FileSink):
    """``metrics.json``."""

    name = "metrics"

    def write(self, rec: Record, metrics: dict[str, Any]) -> None:
        write_metrics(self.folder / "metrics.json", metrics)


class TimeseriesSink(FileSink):
    """``timeseries.parquet``."""

    name = "timeseries"

    def write(self, rec: Record, metrics: dict[str, Any]) -> None:
        write_timeseries(self.folder / "timeseries.parquet", rec,
                         self.prep.geometry.robot_names)
