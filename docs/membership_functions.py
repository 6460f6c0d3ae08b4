"""Draw the OAC / VAC membership functions and control surfaces (docs/membership_functions.png).

Cosic et al. 2013 only draw the sets (Figs. 3 and 4); this figure shows the
ones this project uses, read from :class:`formation_mj.control.cosic2013.fuzzy.FuzzyDesign`
and evaluated with the real controllers, so it cannot drift from the code.

Usage::

    python docs/membership_functions.py [--out docs/membership_functions.png]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from formation_mj.control.cosic2013.fuzzy import ObstacleFuzzy, VehicleFuzzy
from formation_mj.control.cosic2013.fuzzy_design import (
    BEARING_LABELS,
    DISTANCE_LABEL,
    OUTPUT_LABELS,
    VELOCITY_LABELS,
    FuzzyDesign,
    trapezoid_membership,
)

D_KO_LEADER, D_KO_FOLLOWER, D_KV = 0.6, 0.4, 0.6  # activation distances [m], paper Section 5
OUT = Path(__file__).with_suffix(".png")


def _sets(ax: plt.Axes, x: np.ndarray, sets, labels, colors=None) -> None:
    mu = trapezoid_membership(x, sets)
    for k, label in enumerate(labels):
        ax.plot(x, mu[k], label=label, color=None if colors is None else colors[k], lw=1.8)
    ax.set_ylim(-0.03, 1.3)  # head room for the legend
    ax.set_ylabel("membership")
    ax.grid(alpha=0.3)


def draw(out: Path, design: FuzzyDesign | None = None) -> Path:
    """Draw the figure into ``out`` and return the path."""
    design = FuzzyDesign() if design is None else design
    fig, axes = plt.subplots(3, 2, figsize=(12, 12), layout="constrained")
    (ax_d, ax_a), (ax_v, ax_o), (ax_s1, ax_s2) = axes

    lo, hi = design.distance_universe
    x = np.linspace(lo, hi, 801)
    for d_k, name, style in (
        (D_KO_FOLLOWER, "OAC follower d_kO", "-"),
        (D_KO_LEADER, "OAC leader d_kO = VAC d_kV", "--"),
    ):
        mu = trapezoid_membership(x, [design.distance_set(d_k)])[0]
        ax_d.plot(x, mu, style, lw=1.8, label=f"{DISTANCE_LABEL}, {name} = {d_k} m")
    ax_d.set_ylim(-0.03, 1.3)
    ax_d.grid(alpha=0.3)
    ax_d.set_ylabel("membership")
    ax_d.set_xlabel("gap d_TO, d_TV [m]  (< 0: penetrating)")
    ax_d.set_title("Distance (eqs. 6, 7): the only set, Close")
    ax_d.legend(loc="upper right", fontsize=9)
    ax_d.annotate(
        "activation distance d_k",
        (D_KO_FOLLOWER, 0.0),
        (0.55, 0.35),
        arrowprops={"arrowstyle": "->"},
        fontsize=9,
    )

    a = np.linspace(-math.pi, math.pi, 1441)
    _sets(ax_a, a, design.bearing_sets(), BEARING_LABELS, plt.cm.tab10(range(6)))
    ticks = np.arange(-6, 7) * math.pi / 6
    ax_a.set_xticks(ticks, [f"{round(t * 180 / math.pi)}" for t in ticks])
    ax_a.set_xlabel("bearing a_TO, a_TV [deg]  (> 0: object on the left)")
    ax_a.set_title("Bearing (Tables 1, 2)")
    ax_a.legend(loc="upper center", ncol=3, fontsize=9)

    v_lo, v_hi = design.velocity_universe
    v = np.linspace(v_lo, v_hi, 661)
    _sets(ax_v, v, design.velocity_sets(), VELOCITY_LABELS)
    for speed, what in ((0.9, "leader top speed 0.9"), (1.62, "follower top speed 1.62")):
        ax_v.axvline(speed, color="grey", ls=":", lw=1)
        ax_v.text(speed, 0.62, f" {what}", rotation=90, va="bottom", fontsize=8, color="grey")
    ax_v.set_xlabel("closing velocity v_TV = -d/dt d_TV [m/s]  (> 0: approaching)")
    ax_v.set_title("Closing velocity (VAC, Table 2)")
    ax_v.legend(loc="center left", fontsize=9)

    o = np.linspace(-1.0, 1.0, 801)
    colors = plt.cm.coolwarm(np.linspace(0.0, 1.0, 6))
    _sets(ax_o, o, design.output_sets(), OUTPUT_LABELS, colors)
    ax_o.set_xlabel("dw' (normalised; > 0 turns left)")
    ax_o.set_title("Output dw'_OAC, dw'_VAC")
    ax_o.legend(loc="upper center", ncol=3, fontsize=9)

    gap = np.linspace(-0.1, 0.7, 161)
    bearing = np.linspace(-math.pi, math.pi, 241)
    g, b = np.meshgrid(gap, bearing)
    levels = np.linspace(-1.0, 1.0, 41)
    oac = ObstacleFuzzy(D_KO_FOLLOWER, design).evaluate(g, b)
    vac = VehicleFuzzy(D_KV, design).evaluate(g, b, 2.0)
    for ax, z, title in (
        (ax_s1, oac, f"OAC surface dw'(d_TO, a_TO), follower d_kO = {D_KO_FOLLOWER} m"),
        (
            ax_s2,
            vac,
            f"VAC surface at v_TV = 2 m/s (Large row, as printed), d_kV = {D_KV} m",
        ),
    ):
        cs = ax.contourf(g, np.degrees(b), z, levels=levels, cmap="coolwarm")
        # Exact zeros up to rounding: inactive beyond d_k, and the front dead zone
        # where both Large sets are clipped at the same level (AND = min).
        dead = (np.abs(z) < 1e-12).astype(float)
        ax.contourf(g, np.degrees(b), dead, levels=[0.5, 1.5], colors="none", hatches=["//"])
        ax.contour(g, np.degrees(b), dead, levels=[0.5], colors="k", linewidths=0.6)
        ax.text(
            0.62,
            -60.0,
            "dw' = 0\n(d >= d_k)",
            ha="center",
            va="center",
            fontsize=9,
            bbox={"fc": "white", "ec": "none"},
        )
        ax.set_xlabel("gap [m]")
        ax.set_ylabel("bearing [deg]")
        ax.set_yticks(np.arange(-180, 181, 30))
        ax.set_title(title, fontsize=10)
    fig.colorbar(cs, ax=[ax_s1, ax_s2], label="dw'", shrink=0.8)
    fig.suptitle(
        "OAC / VAC fuzzy sets (design choice; the paper only draws Figs. 3-4) - "
        "formation_mj.control.cosic2013.fuzzy.FuzzyDesign()",
        fontsize=12,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    print(draw(parser.parse_args().out))


if __name__ == "__main__":
    main()
