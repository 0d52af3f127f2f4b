"""Files of the baseline study: ``baseline.csv``, ``baseline.md`` and the time-history PNGs."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from halfcar_tune.compute.augmented import UNITS
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.output.files import write_atomic
from halfcar_tune.study.tables.baseline import BaselineResult

__all__ = ["baseline_text", "fmt", "markdown_table", "pipe_table", "write_baseline"]


def fmt(v: float, digits: int = 4) -> str:
    """A number for a report: blank for NaN, ``digits`` significant figures."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if v == 0:
        return "0"
    return f"{v:.{digits}g}"


def pipe_table(rows: list[list[str]]) -> str:
    """A Markdown pipe table; the first row is the header."""
    lines = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    lines += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    return "\n".join(lines)


def markdown_table(df: pd.DataFrame, columns: list[str], digits: int = 4) -> str:
    """A pipe table of ``columns`` of ``df``."""
    rows = [[row[c] if isinstance(row[c], str) else fmt(row[c], digits) for c in columns]
            for _, row in df.iterrows()]
    return pipe_table([columns, *rows])


def _meets(result: BaselineResult) -> list[str]:
    limits = result.plant.scenario.limits.as_dict()
    lines = []
    for m, ev in result.evaluations.items():
        over = [f"{v} ({ev.x90[v] / limits[v]:.2f}x)" for v in TABLE3_VARIABLES
                if ev.x90[v] > limits[v]]
        lines.append(f"- **{m}**: " + ("meets every Table 3 limit" if not over
                                       else "exceeds " + ", ".join(over)))
    return lines


def baseline_text(result: BaselineResult) -> str:
    """The paper's designs as an aligned text table, as the run summary prints them: one row
    per design (passive, CM and ADM with the scenario's weights), x90 / limit per Table 3
    variable (above 1: the limit is broken)."""
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    limits = result.plant.scenario.limits.as_dict()
    head = f"{'design':<10}" + "".join(f"{v:>9}" for v in TABLE3_VARIABLES)
    lines = [head, "-" * len(head)]
    for method, ev in result.evaluations.items():
        label = method if method == "passive" else method.upper()
        lines.append(f"{label:<10}" + "".join(f"{ev.x90[v] / limits[v]:9.3f}"
                                               for v in TABLE3_VARIABLES))
    lines.append("(x90 / limit of each Table 3 variable; CM and ADM with the scenario's "
                 "weights, Table 5)")
    return "\n".join(lines)


def write_baseline(result: BaselineResult, out: Path) -> list[Path]:
    """Write the baseline files into ``out``; return their paths."""
    from halfcar_tune.output.plots import time_history_figure

    out.mkdir(parents=True, exist_ok=True)
    s = result.plant.scenario
    csv = write_atomic(out / "baseline.csv",
                       lambda tmp: result.table.to_csv(tmp, index=False, float_format="%.6g"))
    table = result.table.copy()
    table["unit"] = [UNITS[v] for v in table["variable"]]
    md = out / "baseline.md"
    acc = result.acceleration_ratios
    text = [
        f"# Baseline: the paper's designs on scenario `{s.name}`",
        "",
        f"{s.description}",
        "",
        f"Road: speed {s.road.speed:g} m/s, Gd(n0) = {s.road.gd_n0:.4g} m^3 at "
        f"n0 = {s.road.n0:g} cycle/m, lower cut-off n00 = {s.road.n00:g} cycle/m; profile "
        f"standard deviation {s.road.std * 1e3:.3g} mm. Limits preset `{s.limits_preset}`. "
        "Weights: Table 5, by Bryson's rule.",
        "",
        "## 90 % bounds (x90), ours and the paper's Table 4",
        "",
        markdown_table(table, ["variable", "unit", "passive", "cm", "adm", "limit",
                               "paper_passive", "paper_cm", "paper_adm"]),
        "",
        "## Ratios",
        "",
        markdown_table(table, ["variable", "cm/passive", "adm/passive", "adm/cm",
                               "paper_cm/passive", "paper_adm/passive", "paper_adm/cm"], 3),
        "",
        "## Which limits each design meets (Table 3)",
        "",
        *_meets(result),
        "",
        "## The acceleration limit: 0.2 m/s^2 or 0.2 % g?",
        "",
        "ADM/CM ratios of the passenger-acceleration bounds under each reading of Table 3's "
        "\"0.2% g\" (the limit sets the ADM weight S = w / limit^2), beside the paper's:",
        "",
        markdown_table(acc, ["preset", "acc_limit", "xp1_acc adm/cm", "xp2_acc adm/cm"], 3),
        "",
        "## What differs from the paper, and why",
        "",
        "- The model is derived from the geometry (Lagrange), so K and C are symmetric; the "
        "printed pitch row of Eq. (1) has the opposite sign on its seat and axle terms "
        "(docs/paper-notes.md §1). Eq. (16) is taken from the model, not the print (§3).",
        "- The paper's road is not fully specified (speed, band, generation). Scenario "
        "`paper` scales Gd(n0) so that the passive body bounce matches Table 4; the other "
        "passive bounds then differ from Table 4 because the paper's road and its model "
        "equations (with the pitch-row sign errors) are not ours.",
        "- `xt1, xt2` are absolute axle displacements, as in Table 4 (§9); the tyre "
        "deflections `tyre1, tyre2` are reported separately.",
        "- x90 is exact (stationary covariance, Eq. 22-23 with zero mean), not estimated "
        "from one finite simulation as in the paper.",
        "",
        "## Time histories (one seeded road, the same for every design)",
        "",
        "![passive vs CM](fig3_passive_vs_cm.png)",
        "",
        "![CM vs ADM](fig4_cm_vs_adm.png)",
        "",
        "![actuator forces](fig5_forces.png)",
        "",
    ]
    write_atomic(md, lambda tmp: tmp.write_text("\n".join(text), encoding="utf-8"))
    sims = result.simulations
    body = ["x", "theta", "xp1_acc", "xp2_acc", "tyre1", "tyre2"]
    figs = [
        time_history_figure({"passive": sims["passive"], "CM": sims["cm"]}, body,
                            out / "fig3_passive_vs_cm.png",
                            title=f"Passive (dotted) vs CM (solid), scenario {s.name}"),
        time_history_figure({"CM": sims["cm"], "ADM": sims["adm"]}, body,
                            out / "fig4_cm_vs_adm.png",
                            title=f"CM (dotted) vs ADM (solid), scenario {s.name}"),
        time_history_figure({"CM": sims["cm"], "ADM": sims["adm"]}, ["f1", "f2"],
                            out / "fig5_forces.png",
                            title=f"Actuator forces, CM (dotted) vs ADM (solid), {s.name}"),
    ]
    return [csv, md, *figs]
