"""Matplotlib figures (imported only by the commands that draw)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from halfcar_tune.compute.augmented import UNITS
from halfcar_tune.compute.simulate import SimulationResult

__all__ = ["time_history_figure"]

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
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
