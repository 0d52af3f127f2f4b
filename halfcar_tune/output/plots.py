"""Matplotlib figures (imported only by the commands that draw)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from halfcar_tune.compute.augmented import UNITS
from halfcar_tune.compute.simulate import SimulationResult
from halfcar_tune.output.files import write_atomic

__all__ = [
    "frequency_response_figure",
    "history_figure",
    "importance_figure",
    "pareto_figure",
    "road_psd_figure",
    "time_history_figure",
]

LABELS = {
    "x": "body bounce", "theta": "body pitch", "xp1_acc": "driver acceleration",
    "xp2_acc": "rear passenger acceleration", "tyre1": "front tyre deflection",
    "tyre2": "rear tyre deflection", "f1": "front actuator force", "f2": "rear actuator force",
    "xt1": "front axle", "xt2": "rear axle", "xp1": "driver", "xp2": "rear passenger",
}


def time_history_figure(
    runs: dict[str, SimulationResult],
    variables: Sequence[str],
    path: Path,
    *,
    title: str,
    window: float = 10.0,
    styles: Sequence[str] = (":", "-", "--"),
) -> Path:
    """Plot time histories of ``variables`` for several designs, one panel per variable.

    Parameters
    ----------
    runs : dict
        Design label -> simulation on the same road.
    variables : sequence of str
        Response names.
    path : Path
        Output PNG.
    title : str
        Figure title.
    window : float
        Seconds shown, starting after the transient.
    """
    n = len(variables)
    ncols = 2 if n > 1 else 1
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(11, 2.6 * nrows), sharex=True, squeeze=False)
    for ax, var in zip(axes.flat, variables, strict=False):
        for (label, run), style in zip(runs.items(), styles, strict=False):
            t0 = run.settle
            keep = (run.t >= t0) & (run.t <= t0 + window)
            ax.plot(run.t[keep] - t0, run.outputs[var][keep], style, lw=1.0, label=label)
        ax.set_ylabel(f"{LABELS.get(var, var)} [{UNITS[var]}]", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes.flat[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig: Any, path: Path) -> Path:
    """Write ``fig`` as a PNG to ``path`` whole or not at all (see
    :func:`~halfcar_tune.output.files.write_atomic`), and close it."""
    try:
        return write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    finally:
        plt.close(fig)


OBJECTIVE_LABELS = {
    "comfort": "comfort: acc x90 / limit [-]",
    "handling": "handling: tyre x90 / static deflection [-]",
    "force": "force: x90 / limit [-]",
    "score": "penalty score [-]",
}


def pareto_figure(trials, front, marks: dict[str, tuple[float, ...]], path: Path,
                  *, title: str) -> Path:
    """The three pairwise projections of the objectives: infeasible trials grey, feasible
    trials blue, the Pareto front orange, and the marked designs (Table 5) as stars."""
    pairs = (("comfort", "handling"), ("comfort", "force"), ("handling", "force"))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    done = trials[trials["state"] == "COMPLETE"]
    feas = done[done["feasible"]]
    infeas = done[~done["feasible"]]
    for ax, (a, b) in zip(axes, pairs, strict=True):
        ax.scatter(infeas[a], infeas[b], s=8, c="0.75", label="infeasible", rasterized=True)
        ax.scatter(feas[a], feas[b], s=10, c="tab:blue", alpha=0.6, label="feasible",
                   rasterized=True)
        if len(front):
            f = front.sort_values(a)
            ax.scatter(f[a], f[b], s=18, c="tab:orange", label="Pareto front")
        for (label, vals), marker in zip(marks.items(), ("*", "P", "X"), strict=False):
            va, vb = vals[("comfort", "handling", "force").index(a)], vals[
                ("comfort", "handling", "force").index(b)]
            ax.scatter([va], [vb], s=160, marker=marker, c="tab:red", edgecolors="k",
                       label=label, zorder=5)
        ax.set_xlabel(OBJECTIVE_LABELS[a])
        ax.set_ylabel(OBJECTIVE_LABELS[b])
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def history_figure(trials, objectives: Sequence[str], path: Path, *, title: str
                   ) -> Path:
    """Each objective against the trial number, with the best feasible value so far."""
    fig, axes = plt.subplots(len(objectives), 1, figsize=(10, 2.6 * len(objectives)),
                             sharex=True, squeeze=False)
    done = trials[trials["state"] == "COMPLETE"].sort_values("number")
    for ax, k in zip(axes[:, 0], objectives, strict=True):
        feas = done["feasible"].to_numpy(dtype=bool)
        ax.scatter(done["number"][~feas], done[k][~feas], s=6, c="0.75", label="infeasible",
                   rasterized=True)
        ax.scatter(done["number"][feas], done[k][feas], s=8, c="tab:blue", label="feasible",
                   rasterized=True)
        best = done[k].where(done["feasible"].astype(bool)).cummin().ffill()
        ax.step(done["number"], best, where="post", c="tab:red", lw=1.5,
                label="best feasible so far")
        ax.set_yscale("log")
        ax.set_ylabel(OBJECTIVE_LABELS[k], fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("trial number")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def importance_figure(importances: dict[str, dict[str, float]], path: Path, *, title: str
                      ) -> Path:
    """Grouped bars: the importance of each weight for each objective."""
    import numpy as np

    objectives = list(importances)
    params = sorted({p for d in importances.values() for p in d})
    fig, ax = plt.subplots(figsize=(11, 4.2))
    width = 0.8 / max(1, len(objectives))
    x = np.arange(len(params))
    for i, k in enumerate(objectives):
        ax.bar(x + i * width, [importances[k].get(p, 0.0) for p in params], width,
               label=k)
    ax.set_xticks(x + width * (len(objectives) - 1) / 2, params, rotation=30, fontsize=8)
    ax.set_ylabel("importance (PED-ANOVA) [-]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.suptitle(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def road_psd_figure(n, measured, target, classes, path: Path, *, title: str
                    ) -> Path:
    """Welch PSD of the generated road against the scenario's spectrum and the ISO 8608
    class boundaries (n0-form)."""
    import numpy as np

    fig, ax = plt.subplots(figsize=(8, 5))
    keep = n > 0
    ax.loglog(n[keep], measured[keep], lw=0.8, label="generated road (Welch)")
    ax.loglog(n[keep], target[keep], "k--", lw=1.2, label="scenario spectrum")
    band = np.geomspace(0.011, 2.83, 50)
    for name, c in classes.items():
        if c.upper:
            ax.loglog(band, c.upper * (band / 0.1) ** -2, c="0.6", lw=0.6)
            ax.text(band[0], c.mean * (band[0] / 0.1) ** -2, name, fontsize=8, color="0.4",
                    va="center", ha="right")
    ax.set_xlim(0.005, 5)
    ax.set_ylim(max(1e-10, float(np.min(target[keep])) / 100), None)
    ax.set_xlabel("spatial frequency n [cycle/m]")
    ax.set_ylabel("displacement PSD Gd(n) [m^3]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title + " (grey: ISO 8608 class boundaries A to H)", fontsize=10,
                 parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def frequency_response_figure(f, responses: dict[str, dict[str, Any]], path: Path, *,
                              title: str) -> Path:
    """|passenger acceleration| per unit front-wheel road height, per design."""
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), sharey=True)
    for ax, var in zip(axes, ("xp1_acc", "xp2_acc"), strict=True):
        for label, H in responses.items():
            ax.loglog(f, np.abs(H[var]), lw=1.2, label=label)
        ax.set_xlabel("frequency [Hz]")
        ax.set_title(LABELS[var])
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("|acceleration / road height| [(m/s^2)/m]")
    axes[0].legend(fontsize=8)
    fig.suptitle(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)
