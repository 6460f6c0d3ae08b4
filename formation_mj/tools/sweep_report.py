"""A sweep's ``pareto.png`` and ``summary.md`` (from its result rows).

Per grid point and plant, each criterion (:data:`CRITERIA`) is summarised
over the point's ``ok`` runs (its seeds) as mean, min and max. A grid point
is *ranked* (best settings, Pareto front) only when every one of its runs is
``ok`` and the criterion has a value in each; the others are still listed
and drawn hollow.

The Pareto front is over three objectives at once: the worst robot's RMS
tracking error (lower is better), the smallest footprint-to-obstacle
clearance of any robot (higher is better) and the number of contact events
(lower is better), each the mean over seeds: a ranked grid point is on the
front when no other ranked point of the same plant is at least as good in
all three and better in one.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from formation_mj.tools.sweep_spec import Sweep

#: Criteria of the summary: (row column, "min" or "max" is better, label).
CRITERIA: tuple[tuple[str, str, str], ...] = (
    ("worst.rms_tracking_error_m", "min", "worst-robot RMS tracking error [m]"),
    ("worst.min_obstacle_clearance_m", "max", "min obstacle clearance [m]"),
    ("n_contacts", "min", "contact events"),
    ("min_robot_gap_m", "max", "min robot gap [m]"),
    ("worst.rms_formation_error_m", "min", "worst-follower RMS formation error [m]"),
    ("worst.saturation_fraction", "min", "worst-robot saturation fraction"),
    ("goal_time_s", "min", "goal time [s]"),
)
#: The Pareto objectives (columns of :data:`CRITERIA`).
PARETO: tuple[str, ...] = ("worst.rms_tracking_error_m", "worst.min_obstacle_clearance_m",
                           "n_contacts")
_BETTER: Mapping[str, str] = MappingProxyType({c: how for c, how, _ in CRITERIA})
_LABEL: Mapping[str, str] = MappingProxyType({c: lab for c, _, lab in CRITERIA})
SIZE_PX = (1600, 720)
DPI = 100


@dataclass
class Point:
    """One grid point on one plant, summarised over its seeds.

    Attributes
    ----------
    index : grid point index.
    plant : plant name.
    params : (grid key, value) of the point.
    counts : status → number of runs.
    stats : criterion → (mean, min, max) over the ok runs, or None when no ok
        run has a value (or, for ranking, see :attr:`complete`).
    complete : criterion → every run is ok and has a value.
    """

    index: int
    plant: str
    params: tuple[tuple[str, Any], ...]
    counts: dict[str, int] = field(default_factory=dict)
    stats: dict[str, tuple[float, float, float] | None] = field(default_factory=dict)
    complete: dict[str, bool] = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        return sum(self.counts.values())

    @property
    def all_ok(self) -> bool:
        return self.counts.get("ok", 0) == self.n_runs

    def mean(self, column: str) -> float | None:
        s = self.stats.get(column)
        return None if s is None else s[0]

    def ranked(self, column: str) -> bool:
        return self.all_ok and self.complete.get(column, False)


def summarise(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str]) -> list[Point]:
    """Group rows by (grid point, plant) and summarise each criterion."""
    groups: dict[tuple[int, str], list[Mapping[str, Any]]] = {}
    for r in sorted(rows, key=lambda r: r["run_id"]):
        groups.setdefault((r["grid_point"], r["plant"]), []).append(r)
    points = []
    for (index, plant), rs in sorted(groups.items()):
        p = Point(index, plant, tuple((k, rs[0].get(k)) for k in grid_keys))
        for s in ("ok", "failed", "invalid"):
            p.counts[s] = sum(1 for r in rs if r["status"] == s)
        ok = [r for r in rs if r["status"] == "ok"]
        for col, _, _ in CRITERIA:
            vals = [float(r[col]) for r in ok if r.get(col) is not None]
            p.stats[col] = ((math.fsum(vals) / len(vals), min(vals), max(vals))
                            if vals else None)
            p.complete[col] = len(vals) == len(rs)
        points.append(p)
    return points


def _key(column: str, value: float) -> float:
    """Sort key: smaller is better."""
    return value if _BETTER[column] == "min" else -value


def pareto_front(points: Sequence[Point]) -> list[Point]:
    """The ranked points (of one plant) that no other ranked point dominates."""
    cand = [p for p in points if all(p.ranked(c) for c in PARETO)]
    vec = {id(p): tuple(_key(c, p.mean(c)) for c in PARETO) for p in cand}  # type: ignore[arg-type]

    def dominates(a: Point, b: Point) -> bool:
        va, vb = vec[id(a)], vec[id(b)]
        return all(x <= y for x, y in zip(va, vb, strict=True)) and va != vb

    return [p for p in cand if not any(dominates(q, p) for q in cand if q is not p)]


def best(points: Sequence[Point], column: str) -> Point | None:
    """The ranked point with the best mean of ``column`` (first in grid order on ties)."""
    cand = [p for p in points if p.ranked(column)]
    if not cand:
        return None
    return min(cand, key=lambda p: (_key(column, p.mean(column)), p.index))  # type: ignore[arg-type]


def _varying(grid_keys: Sequence[str], points: Sequence[Point]) -> list[str]:
    return [k for i, k in enumerate(grid_keys)
            if len({repr(p.params[i][1]) for p in points}) > 1]


def _short_names(keys: Sequence[str]) -> dict[str, str]:
    """Last dotted component of each key, or the whole key where that is ambiguous."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last, strict=True)}


def _fmt_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def settings_label(p: Point, keys: Sequence[str], short: bool = True) -> str:
    """``k_oac=14, kp_max=4`` for the varying ``keys`` (``default`` when none)."""
    names = _short_names(keys) if short else {k: k for k in keys}
    vals = dict(p.params)
    return ", ".join(f"{names[k]}={_fmt_value(vals[k])}" for k in keys) or "(single point)"


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "-"
    if abs(x) >= 100 or float(x).is_integer():
        return f"{x:.{max(0, digits - 2)}f}" if not float(x).is_integer() else f"{x:.0f}"
    return f"{x:.{digits}f}"


def _stat(p: Point, column: str) -> str:
    s = p.stats.get(column)
    if s is None:
        return "-"
    mean, lo, hi = s
    if lo == hi:
        return _fmt(mean)
    return f"{_fmt(mean)} [{_fmt(lo)}, {_fmt(hi)}]"


# --------------------------------------------------------------------------
# pareto.png


def _spread_ratio(points: Sequence[Point], column: str) -> float:
    """max / min of the positive values (error-bar ends included) of ``column``."""
    vals = [v for p in points if (s := p.stats.get(column)) is not None for v in s if v > 0]
    return max(vals) / min(vals) if vals else 1.0


#: Label offsets tried around a point, in typographic points (first that fits wins).
_OFFSETS: tuple[tuple[float, float], ...] = tuple(
    (r * dx, r * dy) for r in (12.0, 30.0, 50.0, 75.0)
    for dx, dy in ((1, 0.6), (1, -1), (-1, 0.6), (-1, -1), (0.15, 1.3), (0.15, -1.6)))


def _place_labels(fig: Any, ax: Any, items: Sequence[tuple[float | None, float | None, str]],
                  fontsize: float = 8.5) -> None:
    """Annotate points with boxed labels placed greedily so that no two overlap.

    For each label (in order of the point's height) the first offset of
    :data:`_OFFSETS` is taken whose box stays inside the axes and clears the
    boxes already placed and every labelled point; else the last one.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if fig.canvas is None or not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    ax.autoscale_view()
    px = fig.dpi / 72.0
    inside = ax.get_window_extent()
    pts = [(x, y, t) for x, y, t in items if x is not None and y is not None]
    anchors = [tuple(ax.transData.transform((x, y))) for x, y, _ in pts]
    taken: list[tuple[float, float, float, float]] = [
        (ax_ - 7, ay - 7, ax_ + 7, ay + 7) for ax_, ay in anchors]

    def overlaps(b: tuple[float, float, float, float]) -> bool:
        return any(b[0] < o[2] and o[0] < b[2] and b[1] < o[3] and o[1] < b[3] for o in taken)

    order = sorted(range(len(pts)), key=lambda i: (-anchors[i][1], anchors[i][0]))
    for i in order:
        x, y, text = pts[i]
        ax_, ay = anchors[i]
        w = (0.6 * fontsize * len(text) + 6) * px
        h = (fontsize * 1.5) * px
        choice = _OFFSETS[-1]
        for dx, dy in _OFFSETS:
            cx, cy = ax_ + dx * px, ay + dy * px
            x0 = cx if dx >= 0 else cx - w
            box = (x0, cy - h / 2, x0 + w, cy + h / 2)
            if (box[0] >= inside.x0 and box[2] <= inside.x1 and box[1] >= inside.y0
                    and box[3] <= inside.y1 and not overlaps(box)):
                choice = (dx, dy)
                break
        dx, dy = choice
        cx, cy = ax_ + dx * px, ay + dy * px
        x0 = cx if dx >= 0 else cx - w
        taken.append((x0, cy - h / 2, x0 + w, cy + h / 2))
        ax.annotate(text, (x, y), xytext=(dx, dy), textcoords="offset points",
                    ha="left" if dx >= 0 else "right", va="center", fontsize=fontsize,
                    color="darkred", zorder=7,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="darkred", alpha=0.9,
                              lw=0.6),
                    arrowprops=dict(arrowstyle="-", color="darkred", lw=0.6, shrinkA=0,
                                    shrinkB=4))


_MARKERS: Mapping[str, str] = MappingProxyType({"mujoco": "o", "kinematic": "s"})


def draw_pareto(points: Sequence[Point], grid_keys: Sequence[str], title: str) -> Any:
    """The Pareto figure (matplotlib Figure, Agg, no pyplot)."""
    from matplotlib import colormaps
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    w, h = SIZE_PX
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
    fig.subplots_adjust(left=0.055, right=0.93, bottom=0.10, top=0.86, wspace=0.22)
    ax_c = fig.add_subplot(1, 2, 1)
    ax_n = fig.add_subplot(1, 2, 2)
    fig.suptitle(title, fontsize=12)
    track, clear, cont = PARETO
    drawn = [p for p in points
             if p.stats.get(track) is not None and p.stats.get(clear) is not None]
    keys = _varying(grid_keys, points)
    cont_max = max((p.mean(cont) or 0.0 for p in drawn), default=0.0)
    norm = Normalize(0.0, max(cont_max, 1.0))
    cmap = colormaps["viridis_r"]
    fronts = {pl: pareto_front([p for p in points if p.plant == pl])
              for pl in dict.fromkeys(p.plant for p in points)}
    on_front = {id(p) for f in fronts.values() for p in f}
    for p in drawn:
        tx, cl = p.stats[track], p.stats[clear]
        cn = p.stats.get(cont)
        assert tx is not None and cl is not None
        ranked = all(p.ranked(c) for c in PARETO)
        front = id(p) in on_front
        color = cmap(norm(cn[0])) if cn is not None else "0.5"
        marker = _MARKERS.get(p.plant, "D")
        kw: dict[str, Any] = dict(
            marker=marker, markersize=11 if front else 7, linestyle="none",
            markerfacecolor=color if ranked else "none",
            markeredgecolor="red" if front else (color if ranked else "0.4"),
            markeredgewidth=2.2 if front else 1.0, ecolor="0.55", elinewidth=1.0, capsize=3,
            zorder=5 if front else 3)
        ax_c.errorbar(tx[0], cl[0], xerr=[[tx[0] - tx[1]], [tx[2] - tx[0]]],
                      yerr=[[cl[0] - cl[1]], [cl[2] - cl[0]]], **kw)
        if cn is not None:
            ax_n.errorbar(tx[0], cn[0], xerr=[[tx[0] - tx[1]], [tx[2] - tx[0]]],
                          yerr=[[cn[0] - cn[1]], [cn[2] - cn[0]]], **kw)
    labels = [(p, settings_label(p, keys)) for f in fronts.values() for p in f]
    for ax in (ax_c, ax_n):
        ax.set_xlabel("worst-robot RMS tracking error [m]  (← better)")
        ax.margins(0.12)
        if _spread_ratio(drawn, track) > 20.0:
            from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

            ax.set_xscale("log")
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("worst-robot RMS tracking error [m], log scale  (← better)")
    _place_labels(fig, ax_c, [(p.mean(track), p.mean(clear), t) for p, t in labels])
    _place_labels(fig, ax_n, [(p.mean(track), p.mean(cont), t) for p, t in labels
                              if p.mean(cont) is not None])
    ax_c.set_ylabel("min obstacle clearance over robots [m]  (↑ better)")
    ax_c.set_title("tracking vs obstacle clearance (colour: mean contact events)", fontsize=10)
    ax_n.set_ylabel("contact events per run  (↓ better)")
    ax_n.set_title("tracking vs contacts", fontsize=10)
    for ax in (ax_c, ax_n):
        ax.grid(True, color="0.9", zorder=0)
    if not drawn:
        ax_c.text(0.5, 0.5, "no grid point has an ok run", transform=ax_c.transAxes,
                  ha="center", va="center", fontsize=12, color="0.3")
    cax = fig.add_axes((0.945, 0.10, 0.012, 0.76))
    from matplotlib.cm import ScalarMappable

    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax,
                 label="mean contact events per run")
    handles = [Line2D([], [], marker=_MARKERS.get(pl, "D"), linestyle="none", color="0.35",
                      markersize=8, label=f"{pl} plant") for pl in fronts]
    handles += [
        Line2D([], [], marker="o", linestyle="none", markerfacecolor="white",
               markeredgecolor="red", markeredgewidth=2.2, markersize=10,
               label="Pareto front (tracking ↓, clearance ↑, contacts ↓)"),
        Line2D([], [], marker="o", linestyle="none", markerfacecolor="none",
               markeredgecolor="0.4", markersize=7,
               label="some seeds failed / invalid (not ranked)"),
        Line2D([], [], color="0.55", marker="|", linestyle="-", markersize=10,
               label="mean, bars: min–max over seeds"),
    ]
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=9,
               bbox_to_anchor=(0.5, 0.95), frameon=False)
    return fig


# --------------------------------------------------------------------------
# summary.md


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
    return out


def _seeds_text(seeds: Sequence[int]) -> str:
    if list(seeds) == list(range(len(seeds))):
        return f"seeds 0..{len(seeds) - 1}" if len(seeds) > 1 else "seed 0"
    return "seeds " + ", ".join(map(str, seeds))


def summary_markdown(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> str:
    """The text of ``summary.md``."""
    points = summarise(rows, sweep.grid_keys)
    keys = list(sweep.grid_keys)
    vary = _varying(keys, points)
    n = {s: sum(1 for r in rows if r["status"] == s) for s in ("ok", "failed", "invalid")}
    lines = [
        f"# Sweep summary: `{sweep.source}`",
        "",
        f"Scenario `{sweep.scenario_path}` (sha256 `{sweep.scenario_sha256[:12]}`), plants "
        f"{', '.join(sweep.plants)}, {_seeds_text(sweep.seeds)} per grid point, "
        f"{len(sweep.points())} grid point(s): {len(rows)} runs, ok {n['ok']}, failed "
        f"{n['failed']}, invalid {n['invalid']}.",
        "",
    ]
    if sweep.fixed:
        lines += ["Set for every run: " + ", ".join(f"`{k} = {_fmt_value(v)}`"
                                                    for k, v in sweep.fixed) + ".", ""]
    if keys:
        lines += _table(["grid key", "values"],
                        [[f"`{k}`", ", ".join(_fmt_value(v) for v in vals)]
                         for k, vals in sweep.grid])
        lines.append("")
    lines += [
        "Each value is the mean over the grid point's ok runs (one per seed), with "
        "[min, max] when the seeds differ. `worst.*` is the worst robot of a run (largest "
        "error or saturation, smallest clearance). A grid point is ranked only when all "
        "its runs are ok and have the value (goal time: every seed reached the goal).",
        "",
    ]
    for plant in sweep.plants:
        pts = [p for p in points if p.plant == plant]
        lines += [f"## Best settings per criterion ({plant})", ""]
        trs = []
        for col, how, label in CRITERIA:
            b = best(pts, col)
            trs.append([label, "lowest" if how == "min" else "highest",
                        _stat(b, col) if b else "-",
                        f"g{b.index}: {settings_label(b, vary, short=False)}" if b
                        else "no ranked grid point"])
        lines += _table(["criterion", "best is", "value", "settings"], trs)
        lines += ["", f"## Pareto front ({plant}): tracking ↓, clearance ↑, contacts ↓", ""]
        front = sorted(pareto_front(pts), key=lambda p: p.mean(PARETO[0]))  # type: ignore[arg-type,return-value]
        if front:
            lines += _table(["point", "settings", *(_LABEL[c] for c in PARETO)],
                            [[f"g{p.index}", settings_label(p, vary, short=False),
                              *(_stat(p, c) for c in PARETO)] for p in front])
        else:
            lines.append("No ranked grid point.")
        lines += ["", f"## All grid points ({plant})", ""]
        cols = [c for c, _, _ in CRITERIA]
        lines += _table(["point", "settings", "ok / failed / invalid", *(_LABEL[c] for c in cols)],
                        [[f"g{p.index}", settings_label(p, vary, short=False),
                          f"{p.counts['ok']} / {p.counts['failed']} / {p.counts['invalid']}",
                          *(_stat(p, c) for c in cols)] for p in pts])
        lines.append("")
    bad = [r for r in sorted(rows, key=lambda r: r["run_id"]) if r["status"] != "ok"]
    if bad:
        lines += ["## Failed and invalid runs", ""]

        def first_line(e: Any) -> str:
            s = str(e or "").strip().splitlines()
            text = s[0] if s else ""
            return text if len(text) <= 200 else text[:197] + "..."

        lines += _table(["run", "status", "error"],
                        [[r["run_id"], r["status"], first_line(r["error"])] for r in bad])
        lines.append("")
    return "\n".join(lines)


def write_report(out: Path, sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    """Write ``pareto.png`` and ``summary.md`` into ``out`` (each atomically)."""
    out = Path(out)
    points = summarise(rows, sweep.grid_keys)
    n_seeds = len(sweep.seeds)
    fig = draw_pareto(points, sweep.grid_keys,
                      f"Sweep {Path(sweep.source).name}: scenario "
                      f"{sweep.scenario_path.name}, {len(sweep.points())} grid point(s) × "
                      f"{n_seeds} seed(s) on {', '.join(sweep.plants)}")
    png = out / "pareto.png"
    tmp = out / ".pareto.png.tmp"
    fig.savefig(tmp, format="png", dpi=DPI, metadata={"Software": None})
    os.replace(tmp, png)
    md = out / "summary.md"
    tmp = out / ".summary.md.tmp"
    tmp.write_text(summary_markdown(sweep, rows) + "\n", encoding="utf-8")
    os.replace(tmp, md)
    return [png, md]
