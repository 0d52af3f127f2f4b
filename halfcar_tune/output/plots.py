"""Matplotlib figures (imported only by the commands that draw)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from halfcar_tune.compute.augmented import UNITS
from halfcar_tune.output.files import write_atomic

if TYPE_CHECKING:
    from halfcar_tune.model.road import RoughnessClass
    from halfcar_tune.study.views.report_data import RoadSpectrum

__all__ = [
    "TimeHistory",
    "conditions_figure",
    "frequency_response_figure",
    "history_figure",
    "importance_figure",
    "objective_axes",
    "pareto_figure",
    "road_psd_figure",
    "time_history_figure",
]

LABELS = {
    "x": "body bounce", "theta": "body pitch", "xp1_acc": "driver acceleration",
    "xp2_acc": "rear passenger acceleration", "tyre1": "front tyre deflection",
    "tyre2": "rear tyre deflection", "f1": "front actuator force", "f2": "rear actuator force",
    "xt1": "front axle", "xt2": "rear axle", "xp1": "driver", "xp2": "rear passenger",
    "travel1": "front suspension travel", "travel2": "rear suspension travel",
}


class TimeHistory(Protocol):
    """What :func:`time_history_figure` reads of a simulation
    (:class:`~halfcar_tune.compute.simulate.SimulationResult` or
    :class:`~halfcar_tune.compute.nonlinear.NonlinearResult`)."""

    @property
    def t(self) -> Any: ...
    @property
    def outputs(self) -> Mapping[str, Any]: ...
    @property
    def settle(self) -> float: ...


SATURATION_STYLE: dict[str, Any] = {"color": "tab:red", "ls": "--", "lw": 0.9, "gid": "saturation"}
"""The +-max_force lines of :func:`time_history_figure` (``gid`` ``saturation``)."""
LIMIT_STYLE: dict[str, Any] = {"color": "0.35", "ls": (0, (6, 2, 1, 2)), "lw": 0.8, "gid": "limit"}
"""The +-limit lines of :func:`time_history_figure` (dash-dot, ``gid`` ``limit``)."""


def time_history_figure(
    runs: Mapping[str, TimeHistory],
    variables: Sequence[str],
    path: Path,
    *,
    title: str,
    window: float = 10.0,
    styles: Sequence[str] = (":", "-", "--"),
    saturation: Mapping[str, float] | None = None,
    limits: Mapping[str, float] | None = None,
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
    saturation : dict, optional
        Variable -> actuator force limit [N]: dashed red lines at +-it
        (:data:`SATURATION_STYLE`), which an exerted force cannot pass.
    limits : dict, optional
        Variable -> Table 3 limit [its unit]: grey dash-dot lines at +-it
        (:data:`LIMIT_STYLE`). The limit bounds x90, not ``|y|``: a response within its
        limit still crosses the line about 10 % of the time.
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
        for lines, line_style in ((limits, LIMIT_STYLE), (saturation, SATURATION_STYLE)):
            if lines and var in lines:
                for sign in (1.0, -1.0):
                    ax.axhline(sign * lines[var], **line_style)
        ax.set_ylabel(f"{LABELS.get(var, var)} [{UNITS[var]}]", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.suptitle(title, parse_math=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / fig.get_figheight()))
    fig.legend(handles, labels, loc="upper center", ncols=len(labels), fontsize=9,
               bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()), frameon=False)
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


LIMIT_LINES = {"comfort": 1.0, "force": 1.0}
"""Where an objective meets its Table 3 limit (the acceleration and the force limit)."""


def objective_axes(comfort: str = "raw") -> tuple[dict[str, str], dict[str, float]]:
    """Axis labels of the objectives and the limit lines to draw, for a comfort measure.

    Parameters
    ----------
    comfort : {"raw", "wk"}
        The study's comfort measure. With ``wk`` the comfort axis is the ISO 2631-1
        Wk-weighted acceleration x90 / limit, while feasibility is judged on the raw
        accelerations (:mod:`halfcar_tune.study.problem.objectives`): a design is feasible or not
        at any Wk comfort, so that axis carries no limit line.

    Returns
    -------
    labels : dict
        Objective -> axis label.
    lines : dict
        Objective -> value [-] where it meets its Table 3 limit (only the objectives whose
        limit is a line on their own axis).
    """
    labels = dict(OBJECTIVE_LABELS)
    lines = dict(LIMIT_LINES)
    if comfort == "wk":
        labels["comfort"] = "comfort: Wk-weighted acc x90 / limit [-]"
        del lines["comfort"]
    return labels, lines


def _log_ticks(axis: Any) -> None:
    """Label the minor ticks of a log axis too (most projections span less than a decade,
    where the major ticks alone leave it bare)."""
    axis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(_MinorLogLabels())
    axis.set_tick_params(which="minor", labelsize=7)


class _MinorLogLabels(matplotlib.ticker.Formatter):
    """Minor tick labels of a log axis as plain numbers (``0.03``): every one on an axis of
    up to 0.6 decade, those at 2, 3 and 5 times a power of ten up to 1.5 decades, at 3 times
    a power of ten up to 4 decades, none on a wider axis."""

    def __call__(self, x: float, pos: int | None = None) -> str:
        lo, hi = sorted(self.axis.get_view_interval()) if self.axis else (x, x)
        if not (x > 0 and lo > 0):
            return ""
        decades = math.log10(hi / lo)
        mantissa = round(x / 10 ** math.floor(math.log10(x) + 1e-9))
        shown = (range(2, 10) if decades <= 0.6 else (2, 3, 5) if decades <= 1.5
                 else (3,) if decades <= 4 else ())
        if mantissa not in shown:
            return ""
        return f"{x:g}"


def pareto_figure(trials, front, marks: dict[str, tuple[float, ...]], path: Path,
                  *, title: str, comfort: str = "raw") -> Path:
    """The three pairwise projections of the objectives: infeasible trials grey, feasible
    trials blue, the Pareto front orange, the marked designs (Table 5) as stars, and the
    limit lines comfort = 1 (raw comfort only, see :func:`objective_axes`) and force = 1;
    one legend for the figure."""
    labels, limit_lines = objective_axes(comfort)
    pairs = (("comfort", "handling"), ("comfort", "force"), ("handling", "force"))
    names = ("comfort", "handling", "force")
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.0))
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
            ax.scatter([vals[names.index(a)]], [vals[names.index(b)]], s=160, marker=marker,
                       c="tab:red", edgecolors="k", label=label, zorder=5)
        ax.set_xscale("log")
        ax.set_yscale("log")
        if a in limit_lines:
            ax.axvline(limit_lines[a], c="k", ls="--", lw=0.9, label="limit (= 1)")
        if b in limit_lines:
            ax.axhline(limit_lines[b], c="k", ls="--", lw=0.9, label="limit (= 1)")
        ax.set_xlabel(labels[a])
        ax.set_ylabel(labels[b])
        for axis in (ax.xaxis, ax.yaxis):
            _log_ticks(axis)
        ax.grid(alpha=0.3, which="both")
    unique: dict[str, Any] = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            unique.setdefault(label, h)
    fig.suptitle(title, parse_math=False)
    fig.legend(list(unique.values()), list(unique), loc="lower center", ncols=len(unique),
               fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path)


def history_figure(trials, objectives: Sequence[str], path: Path, *, title: str,
                   comfort: str = "raw") -> Path:
    """Each objective against the trial number, with the best feasible value so far
    (labelled for the comfort measure, see :func:`objective_axes`)."""
    labels = objective_axes(comfort)[0]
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
        _log_ticks(ax.yaxis)
        ax.set_ylabel(labels[k], fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("trial number")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def hypervolume_figure(numbers: Any, hypervolume: Any, refined: Any, path: Path, *,
                       title: str) -> Path:
    """Hypervolume of the feasible front against the trial number; refined trials marked."""
    fig, ax = plt.subplots(figsize=(10, 3.2))
    ax.step(numbers, hypervolume, where="post", c="tab:blue", lw=1.5,
            label="hypervolume after each trial")
    if refined is not None and refined.any():
        ax.scatter(numbers[refined], hypervolume[refined], s=14, c="tab:orange", zorder=3,
                   label="local refinement")
    ax.set_xlabel("trial number")
    ax.set_ylabel("hypervolume, reference (1, 1, 1)", fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def importance_figure(importances: Mapping[str, Mapping[str, float]], path: Path, *,
                      title: str) -> Path:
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


def road_psd_figure(spectrum: RoadSpectrum, classes: Mapping[str, RoughnessClass],
                    path: Path, *, title: str) -> Path:
    """Welch PSD of the generated road against the scenario's spectrum, the exact spectrum
    of the sampled profile up to the Nyquist frequency, and the ISO 8608 classes as shaded
    bands between their boundaries (n0-form, ``Gd(n0) (n / 0.1)^-2``).

    Each class's letter is written inside its band, at its geometric middle, at the
    left-most of a few spatial frequencies where it is inside the axes and at least a factor
    3 away from the road's spectrum (so that no curve runs through a letter).
    """
    import numpy as np

    fig, ax = plt.subplots(figsize=(9, 5.6))
    keep = (spectrum.n > 0) & (spectrum.n <= spectrum.nyquist)
    n = spectrum.n[keep]
    lo_n, hi_n = 0.005, spectrum.nyquist * 1.25
    floor = float(np.min(spectrum.measured[keep])) / 3
    top = float(np.max(spectrum.target[keep])) * 30
    band = np.geomspace(lo_n, hi_n, 60)
    for i, c in enumerate(classes.values()):
        lower = np.maximum(c.lower * (band / 0.1) ** -2, floor / 10)
        upper = c.upper * (band / 0.1) ** -2
        ax.fill_between(band, lower, upper, color="0.86" if i % 2 else "0.94", lw=0,
                        zorder=0)
        ax.loglog(band, upper, c="0.6", lw=0.6, zorder=1)
        for x in (0.008, 0.03, 0.3, 3.0):
            mid = c.mean * (x / 0.1) ** -2  # the geometric middle of the band
            road = float(np.interp(x, n, spectrum.target[keep]))
            if lo_n < x < hi_n and floor * 2 < mid < top / 2 and not 1 / 3 < mid / road < 3:
                ax.text(x, mid, c.name, fontsize=10, color="0.3", ha="center", va="center",
                        zorder=2)
                break
    ax.loglog(n, spectrum.measured[keep], lw=0.8, c="tab:blue",
              label=f"generated road (Welch, {spectrum.length / 1e3:.0f} km)", zorder=3)
    ax.loglog(n, spectrum.target[keep], "k--", lw=1.2, label="scenario spectrum Gd(n)",
              zorder=4)
    ax.loglog(n, spectrum.sampled[keep], c="tab:red", ls=":", lw=1.6, zorder=4,
              label=f"exact spectrum of its samples (every {spectrum.spacing:.3g} m)")
    ax.axvline(spectrum.nyquist, c="tab:red", lw=0.8, alpha=0.7)
    ax.text(spectrum.nyquist, top / 3, "Nyquist ", color="tab:red", fontsize=8,
            rotation=90, va="top", ha="right")
    ax.set_xlim(lo_n, hi_n)
    ax.set_ylim(floor, top)
    ax.set_xlabel("spatial frequency n [cycle/m]")
    ax.set_ylabel("displacement PSD Gd(n) [m^3]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="lower left", framealpha=0.95)
    ax.set_title(title + " (shaded bands: ISO 8608 classes, each letter between its "
                 "boundaries)", fontsize=10, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def frequency_response_figure(f, responses: Mapping[str, Mapping[str, Any]], path: Path, *,
                              title: str, styles: Sequence[str] = (":", "-", "--")) -> Path:
    """|passenger acceleration| per unit front-wheel road height, per design (the line
    styles of :func:`time_history_figure`)."""
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), sharey=True)
    for ax, var in zip(axes, ("xp1_acc", "xp2_acc"), strict=True):
        for (label, H), style in zip(responses.items(), styles, strict=False):
            ax.loglog(f, np.abs(H[var]), style, lw=1.2, label=label)
        ax.set_xlabel("frequency [Hz]")
        ax.set_title(LABELS[var])
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("|acceleration / road height| [(m/s^2)/m]")
    axes[0].legend(fontsize=8)
    fig.suptitle(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def disk_margin_figure(curves: Mapping[str, Any], path: Path, *, limit: float | None,
                       title: str) -> Path:
    """The balanced multi-loop disk margin ``1 / mu((S - T) / 2)`` over frequency, per design
    (``curves``: label -> (frequencies [Hz], margin [-])), with the scenario's limit."""
    fig, ax = plt.subplots(figsize=(8, 4.4))
    for label, (f, curve) in curves.items():
        ax.semilogx(f, curve, lw=1.2, label=label)
    if limit is not None:
        ax.axhline(limit, color="k", ls="--", lw=1, label=f"limit {limit:g}")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("disk margin [-]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.suptitle(title, parse_math=False)
    fig.tight_layout()
    return _save(fig, path)


def conditions_figure(designs: Mapping[str, Any], conditions: Sequence[str],
                      variables: Sequence[str], path: Path, *, title: str) -> Path:
    """Heat maps of x90 / limit, one panel per design: a row per operating condition, a
    column per Table 3 variable, the colour centred on 1 (the limit; red above it), each
    cell labelled with its value.

    Parameters
    ----------
    designs : mapping
        Design label -> array (conditions x variables) of x90 / limit [-].
    """
    import numpy as np
    from matplotlib.colors import TwoSlopeNorm

    n = len(designs)
    top = max(1.5, *(float(np.max(r)) for r in designs.values()))
    norm = TwoSlopeNorm(vmin=0.0, vcenter=1.0, vmax=top)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 0.32 * len(conditions) + 2.2),
                             squeeze=False, sharey=True)
    image = None
    for ax, (label, ratios) in zip(axes[0], designs.items(), strict=True):
        r = np.asarray(ratios, dtype=float)
        image = ax.imshow(r, cmap="RdYlGn_r", norm=norm, aspect="auto")
        for (i, j), v in np.ndenumerate(r):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=6.5,
                    fontweight="bold" if v > 1 else "normal")
        ax.set_xticks(range(len(variables)), list(variables), rotation=45, fontsize=7,
                      ha="right")
        ax.set_yticks(range(len(conditions)), list(conditions), fontsize=7)
        failing = int(np.sum(np.any(r > 1, axis=1)))
        ax.set_title(f"{label}: {failing} of {len(conditions)} conditions exceed a limit",
                     fontsize=8, parse_math=False)
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8, label="x90 / limit [-]")
    fig.suptitle(title, parse_math=False)
    return _save(fig, path)
