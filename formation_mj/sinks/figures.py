"""The paper's figures for one run: ``trajectory.png``, ``states.png``, ``controls.png``.

* ``trajectory.png`` (Fig. 7): the plane with the obstacles, their borders
  enlarged by the robot footprint (dashed), every robot's reference path
  (dashed) and realised path (solid) in its colour, robot snapshots (footprint
  and heading) every :data:`SNAPSHOT_PERIOD` seconds, start, goal, mode
  switches and contacts.
* ``states.png`` (Fig. 5): x, y and phi of every robot against its reference,
  and the tracking error |e_z|, over time; spans out of the formation mode
  (a convoy, the ramp into it) shaded. When the controllers do not see the
  true pose (``[sensing]``: an estimator or pose fixes), a fifth panel: the
  estimation error, the distance from the pose they saw to the truth.
* ``controls.png`` (Fig. 6): one panel per robot with the commanded (after
  saturation) and actual left and right wheel speeds and the ±limit.

Drawn with matplotlib's Agg canvas through :class:`matplotlib.figure.Figure`
(no pyplot, no global backend switch, no display), at fixed pixel sizes
(:data:`SIZES_PX`) with fixed margins (a layout engine would double the
drawing time). :func:`figure_data_from_run` takes a finished run,
:func:`figure_data_from_dir` re-reads ``timeseries.parquet`` and
``metrics.json`` so ``formation-mj plot DIR`` re-draws without simulating.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from formation_mj.sinks import FileSink
from formation_mj.sinks.shapes import robot_color

#: Figure file → (width, height) in pixels.
SIZES_PX: Mapping[str, tuple[int, int]] = MappingProxyType({
    "trajectory.png": (1500, 750),
    "states.png": (1200, 1100),
    "controls.png": (1200, 950),
})
DPI = 100
#: Legend of the shaded spans (mode other than the formation).
_SHADE_LABEL = "not in formation (convoy / ramp)"
#: Time between robot snapshots in ``trajectory.png`` [s].
SNAPSHOT_PERIOD = 5.0
#: Per-robot columns the figures use (timeseries.parquet names).
COLUMNS: tuple[str, ...] = (
    "x", "y", "phi", "ref_x", "ref_y", "ref_phi", "cmd_left", "cmd_right", "wheel_left",
    "wheel_right", "tracking_error",
)
#: Columns drawn when the run has them (the sensing layer's estimation error [m]).
OPTIONAL_COLUMNS: tuple[str, ...] = ("pose_error",)


@dataclass(frozen=True)
class FigureData:
    """What the figures need, from a run or from its output folder.

    Attributes
    ----------
    scenario, plant : names for the titles.
    robot_names : leader first.
    t : (steps,) control-step times [s].
    series : column (:data:`COLUMNS`) → (steps, robots) array [m, rad, rad/s].
    shaded : (steps,) True where the controller is not in its formation mode
        (mode 0), e.g. in or ramping into a convoy.
    metrics : the ``metrics.json`` dictionary (obstacles, footprint, wheel
        limits, goal, contacts, mode switches, completed/failure).
    """

    scenario: str
    plant: str
    robot_names: tuple[str, ...]
    t: np.ndarray
    series: dict[str, np.ndarray]
    shaded: np.ndarray
    metrics: dict[str, Any]


def figure_data_from_run(robot_names: tuple[str, ...], rec: Any,
                         metrics: dict[str, Any]) -> FigureData:
    """FigureData of a finished run (a :class:`~formation_mj.simulation.Record`)."""
    r = rec.trimmed()
    return FigureData(metrics["scenario"], metrics["plant"], tuple(robot_names), r.t,
                      {c: r.series[c] for c in (*COLUMNS, *OPTIONAL_COLUMNS) if c in r.series},
                      r.mode != 0, metrics)


def figure_data_from_dir(folder: Path) -> FigureData:
    """FigureData from ``folder/timeseries.parquet`` and ``folder/metrics.json``.

    Raises
    ------
    FileNotFoundError
        If either file is missing.
    ValueError
        If a file cannot be read or lacks a needed column or key.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(folder)
    mpath, tpath = folder / "metrics.json", folder / "timeseries.parquet"
    for p in (mpath, tpath):
        if not p.is_file():
            raise FileNotFoundError(f"{p}: not found")
    try:
        metrics = json.loads(mpath.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{mpath}: cannot read JSON: {exc}") from None
    for key in ("scenario", "plant", "robots", "obstacles", "footprint_radius_m",
                "wheel_speed_max_rad_s", "goal"):
        if key not in metrics:
            raise ValueError(f"{mpath}: missing key {key!r}")
    try:
        have = set(pq.read_schema(tpath).names)
        optional = [c for c in OPTIONAL_COLUMNS if c in have]
        table = pq.read_table(tpath, columns=["t", "robot", "mode", *COLUMNS, *optional])
    except Exception as exc:  # pyarrow raises several types for bad or missing columns
        raise ValueError(f"{tpath}: cannot read: {exc}") from None
    # Robot order (leader first) is the order of the parquet's robot dictionary;
    # metrics.json has sorted keys.
    col = table["robot"].combine_chunks()
    if isinstance(col, pa.DictionaryArray):
        names = tuple(str(v) for v in col.dictionary.to_pylist())
        robot = np.asarray(col.dictionary.to_numpy(zero_copy_only=False)).astype(str)[
            col.indices.to_numpy(zero_copy_only=False)]
    else:
        robot = np.asarray(col.to_numpy(zero_copy_only=False)).astype(str)
        names = tuple(dict.fromkeys(robot.tolist()))
    if table.num_rows == 0:
        # A run that failed at t = 0 has no rows, and parquet keeps no dictionary
        # without them: the robots are metrics.json's (leader first).
        names = ("leader", *sorted((r for r in metrics["robots"] if r != "leader"),
                                   key=lambda r: (len(r), r)))
    masks = [robot == name for name in names]
    if not names or set(names) != set(metrics["robots"]) or any(
            m.sum() != masks[0].sum() for m in masks):
        raise ValueError(f"{tpath}: robots {list(names)} do not match {mpath}")
    t = table["t"].to_numpy()[masks[0]]
    series = {c: np.stack([table[c].to_numpy()[m] for m in masks], axis=1)
              for c in (*COLUMNS, *optional)}
    mode = np.asarray(table["mode"].to_numpy(zero_copy_only=False)).astype(str)[masks[0]]
    first = str(mode[0]) if len(mode) else ""
    held = metrics.get("modes", [first])[0] if metrics.get("modes") else first
    return FigureData(metrics["scenario"], metrics["plant"], names, t, series, mode != held,
                      metrics)


def _rgb(i: int) -> tuple[float, float, float]:
    r, g, b = robot_color(i)
    return r / 255.0, g / 255.0, b / 255.0


def _title(d: FigureData, what: str) -> str:
    m = d.metrics
    status = "" if m.get("completed", True) else f" — STOPPED at {d.t[-1] if len(d.t) else 0:.2f} s"
    return (f"{what}: scenario '{d.scenario}' on the {d.plant} plant "
            f"({m.get('controller_label', '?')}, seed {m.get('seed', '?')}){status}")


def _shade_convoy(ax: Any, d: FigureData, label: bool) -> None:
    """Shade the spans where the fleet is out of the formation mode (a convoy, a ramp)."""
    c = d.shaded
    if not c.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], c.astype(int), [0]])))
    h = float(d.t[1] - d.t[0]) if len(d.t) > 1 else 0.0
    for j, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        ax.axvspan(d.t[a], d.t[b - 1] + h, color="0.88", zorder=0,
                   label=_SHADE_LABEL if label and j == 0 else None)


def draw_obstacles(ax: Any, metrics: dict[str, Any], border: str = "--",
                   border_colour: str = "0.35") -> None:
    """Obstacles of a run (from metrics.json) with their borders enlarged by the footprint.

    Filled cylinders numbered 1.. as in the paper's Fig. 7, and the border
    the robot's centre must stay outside of (radius + footprint radius).
    """
    from matplotlib.patches import Circle

    fp = float(metrics["footprint_radius_m"])
    for k, o in enumerate(metrics["obstacles"]):
        cx, cy = o["center"]
        ax.add_patch(Circle((cx, cy), o["radius"], facecolor="#8c5a40", edgecolor="#5a3a28",
                            alpha=0.85, zorder=2))
        ax.add_patch(Circle((cx, cy), o["radius"] + fp, fill=False, edgecolor=border_colour,
                            linestyle=border, linewidth=1.0, zorder=2))
        ax.annotate(str(k + 1), (cx, cy), ha="center", va="center", color="white",
                    fontsize=11, fontweight="bold", zorder=3)


def draw_trajectory(d: FigureData) -> Any:
    """Fig. 7: paths among the obstacles; returns the matplotlib Figure."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    w, h = SIZES_PX["trajectory.png"]
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.08, top=0.94)
    ax = fig.add_subplot()
    m = d.metrics
    fp = float(m["footprint_radius_m"])
    draw_obstacles(ax, m)
    s = d.series
    steps = len(d.t)
    h_t = float(d.t[1] - d.t[0]) if steps > 1 else 1.0
    snaps = np.arange(0, steps, max(1, round(SNAPSHOT_PERIOD / h_t)))
    for i in range(len(d.robot_names)):
        col = _rgb(i)
        if steps:
            ax.plot(s["ref_x"][:, i], s["ref_y"][:, i], "--", color=col, linewidth=1.0,
                    alpha=0.8, zorder=4)
            ax.plot(s["x"][:, i], s["y"][:, i], "-", color=col, linewidth=1.8, zorder=5)
            ax.plot(s["x"][0, i], s["y"][0, i], "o", color=col, markersize=5, zorder=6)
        for k in snaps:
            x, y, phi = s["x"][k, i], s["y"][k, i], s["phi"][k, i]
            ax.add_patch(Circle((x, y), fp, facecolor=(*col, 0.18), edgecolor=col,
                                linewidth=1.0, zorder=6))
            ax.plot([x, x + fp * np.cos(phi)], [y, y + fp * np.sin(phi)], "-", color=col,
                    linewidth=1.5, zorder=7)
            if i == 0:
                ax.annotate(f"{d.t[k]:.0f} s", (x, y + fp), xytext=(0, 3),
                            textcoords="offset points", ha="center", va="bottom",
                            fontsize=8, color="0.2", zorder=8)
    gx, gy = m["goal"]
    ax.plot(gx, gy, marker="*", color="black", markersize=14, zorder=8)
    for sw in m.get("mode_switches", []):
        k = min(round(sw["t"] / h_t), steps - 1) if steps else None
        if k is None or k < 0:
            continue
        ax.plot(s["x"][k, 0], s["y"][k, 0], marker="D", color="black", markersize=6, zorder=8)
        ax.annotate(f"→ {sw['to']} {sw['t']:.1f} s", (s["x"][k, 0], s["y"][k, 0]),
                    xytext=(0, -16), textcoords="offset points", ha="center", fontsize=8,
                    zorder=8)
    for ev in m.get("contacts", []):
        px, py = ev["point"][:2]
        ax.plot(px, py, marker="X", color="red", markersize=10, zorder=9)
        ax.annotate(f"{ev['a']}–{ev['b']} {1000 * ev['max_penetration_m']:.0f} mm",
                    (px, py), xytext=(6, 6), textcoords="offset points", fontsize=8,
                    color="red", zorder=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, color="0.9", zorder=0)
    ax.set_title(_title(d, "Trajectories (cf. Fig. 7)"))
    handles = [Line2D([], [], color=_rgb(i), linewidth=1.8, label=f"{n} realised")
               for i, n in enumerate(d.robot_names)]
    handles += [Line2D([], [], color="0.3", linestyle="--", linewidth=1.0,
                       label="reference (robot colour)"),
                Line2D([], [], color="0.35", linestyle="--", linewidth=1.0,
                       label=f"obstacle + footprint {fp:.2f} m"),
                Line2D([], [], color="0.3", marker="o", linestyle="none", markerfacecolor="none",
                       markersize=10, label=f"robot every {SNAPSHOT_PERIOD:g} s"),
                Line2D([], [], color="black", marker="*", linestyle="none", markersize=12,
                       label="goal")]
    if m.get("mode_switches"):
        handles.append(Line2D([], [], color="black", marker="D", linestyle="none",
                              label="mode switch (leader)"))
    if m.get("contacts"):
        handles.append(Line2D([], [], color="red", marker="X", linestyle="none",
                              label="contact (deepest point)"))
    ax.legend(handles=handles, loc="lower right", fontsize=9, framealpha=0.9)
    return fig


def draw_states(d: FigureData) -> Any:
    """Fig. 5: x, y, phi against the references and |e_z| over time."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    w, h = SIZES_PX["states.png"]
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
    fig.subplots_adjust(left=0.08, right=0.99, bottom=0.05, top=0.90, hspace=0.08)
    s = d.series
    rows = (("x", "x [m]"), ("y", "y [m]"), ("phi", "φ [rad]"),
            ("tracking_error", "tracking error |e_z| [m]"))
    if "pose_error" in s:
        rows += (("pose_error", "estimation error [m]"),)
    axes = fig.subplots(len(rows), 1, sharex=True)
    for r, (ax, (var, label)) in enumerate(zip(axes, rows, strict=True)):
        _shade_convoy(ax, d, label=r == 0)
        for i, _ in enumerate(d.robot_names):
            col = _rgb(i)
            ax.plot(d.t, s[var][:, i], "-", color=col, linewidth=1.4)
            if var not in ("tracking_error", "pose_error"):
                ax.plot(d.t, s[f"ref_{var}"][:, i], "--", color=col, linewidth=1.0, alpha=0.9)
        ax.set_ylabel(label)
        ax.grid(True, color="0.9")
    axes[-1].set_xlabel("time [s]")
    handles = [Line2D([], [], color=_rgb(i), label=n) for i, n in enumerate(d.robot_names)]
    handles += [Line2D([], [], color="0.3", label="realised"),
                Line2D([], [], color="0.3", linestyle="--", label="reference")]
    if d.shaded.any():
        from matplotlib.patches import Patch

        handles.append(Patch(color="0.88", label=_SHADE_LABEL))
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.955),
               ncol=len(handles), fontsize=9, frameon=False)
    fig.suptitle(_title(d, "States (cf. Fig. 5)"), y=0.99)
    return fig


def draw_controls(d: FigureData) -> Any:
    """Fig. 6: commanded and actual wheel speeds with the limits, per robot."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    w, h = SIZES_PX["controls.png"]
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
    n = len(d.robot_names)
    fig.subplots_adjust(left=0.08, right=0.99, bottom=0.06, top=0.89, hspace=0.1)
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    s = d.series
    wmax = d.metrics["wheel_speed_max_rad_s"]
    for i, (ax, name) in enumerate(zip(axes, d.robot_names, strict=True)):
        _shade_convoy(ax, d, label=False)
        lim = float(wmax[name])
        ax.plot(d.t, s["cmd_left"][:, i], "-", color="#1f77b4", linewidth=1.2,
                label="left command")
        ax.plot(d.t, s["cmd_right"][:, i], "-", color="#d62728", linewidth=1.2,
                label="right command")
        ax.plot(d.t, s["wheel_left"][:, i], ":", color="#0b3d66", linewidth=1.2,
                label="left actual")
        ax.plot(d.t, s["wheel_right"][:, i], ":", color="#7a1010", linewidth=1.2,
                label="right actual")
        for sign in (1.0, -1.0):
            ax.axhline(sign * lim, color="black", linestyle="--", linewidth=1.0)
        ax.set_ylim(-1.15 * lim, 1.15 * lim)
        ax.set_ylabel(f"{name}\nwheel speed [rad/s]")
        ax.grid(True, color="0.9")
        ax.annotate(f"limit ±{lim:g} rad/s", (1.0, 1.0), xycoords="axes fraction",
                    xytext=(-4, -4), textcoords="offset points", ha="right", va="top",
                    fontsize=8)
    axes[-1].set_xlabel("time [s]")
    handles, labels = axes[0].get_legend_handles_labels()
    handles, labels = handles[:4], labels[:4]
    handles.append(Line2D([], [], color="black", linestyle="--"))
    labels.append("wheel speed limit")
    if d.shaded.any():
        handles.append(Patch(color="0.88"))
        labels.append(_SHADE_LABEL)
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.955),
               ncol=len(handles), fontsize=9, frameon=False)
    fig.suptitle(_title(d, "Wheel speeds after saturation and actual (cf. Fig. 6)"), y=0.99)
    return fig


#: Figure file → function drawing it.
DRAW: Mapping[str, Callable[[FigureData], Any]] = MappingProxyType({
    "trajectory.png": draw_trajectory, "states.png": draw_states,
    "controls.png": draw_controls})


def write_figures(folder: Path, d: FigureData) -> list[Path]:
    """Draw the three figures into ``folder``; returns the files written.

    Each PNG is written to a temporary name and renamed, so a figure file is
    never half-written. PNG metadata carries no date (deterministic bytes).
    """
    folder = Path(folder)
    out = []
    for name, draw in DRAW.items():
        fig = draw(d)
        path = folder / name
        tmp = folder / f".{name}.tmp"
        fig.savefig(tmp, format="png", dpi=DPI, metadata={"Software": None},
                    pil_kwargs={"compress_level": 1})
        os.replace(tmp, path)
        out.append(path)
    return out


class FigureSink(FileSink):
    """``trajectory.png``, ``states.png``, ``controls.png``."""

    name = "figures"

    def write(self, rec: Any, metrics: dict[str, Any]) -> None:
        write_figures(self.folder, figure_data_from_run(self.prep.geometry.robot_names, rec,
                                                        metrics))
