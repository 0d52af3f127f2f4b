"""Study outputs: ``trials.csv``, ``pareto.csv`` and the end-of-run summary table."""

from __future__ import annotations

import math
from pathlib import Path

import optuna
import pandas as pd

from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.output.files import write_atomic
from halfcar_tune.study.objectives import OBJECTIVES, measure
from halfcar_tune.study.results import pareto_frame, trials_frame

__all__ = ["summary_frame", "summary_text", "write_study_csvs"]


def write_study_csvs(study: optuna.Study, out: Path) -> tuple[Path, Path, pd.DataFrame]:
    """Write ``trials.csv`` and ``pareto.csv`` into ``out``, each whole or not at all; return
    the paths and the trials.

    Raises
    ------
    OutputError
        A file cannot be written (the message names it).
    """
    trials = trials_frame(study)
    front = pareto_frame(trials)
    paths = [_write_csv(frame, out / name)
             for frame, name in ((trials, "trials.csv"), (front, "pareto.csv"))]
    return paths[0], paths[1], trials


def _write_csv(frame: pd.DataFrame, path: Path) -> Path:
    return write_atomic(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.8g"))


def summary_frame(trials: pd.DataFrame, plant: Plant, method: str, comfort: str
                  ) -> pd.DataFrame:
    """The paper's Table 5 design beside the best feasible trial of each objective."""
    limits = plant.scenario.limits.as_dict()
    base = measure(plant, method, plant.scenario.weights, comfort=comfort)
    rows = [{"design": f"Table 5 {method.upper()}", "trial": "",
             **{k: getattr(base, k) for k in OBJECTIVES},
             **{v: base.x90[v] / limits[v] for v in TABLE3_VARIABLES}}]
    feas = trials[trials["feasible"]]
    for k in OBJECTIVES:
        if feas.empty:
            continue
        best = feas.loc[feas[k].idxmin()]
        rows.append({"design": f"best {k}", "trial": int(best["number"]),
                     **{o: best[o] for o in OBJECTIVES},
                     **{v: best[f"x90_{v}"] / limits[v] for v in TABLE3_VARIABLES}})
    return pd.DataFrame(rows)


def summary_text(df: pd.DataFrame) -> str:
    """The summary as an aligned text table (objectives, then x90/limit per variable)."""
    cols = ["design", "trial", *OBJECTIVES, *TABLE3_VARIABLES]
    head = f"{'design':<16}{'trial':>6}" + "".join(f"{c:>9}" for c in cols[2:])
    lines = [head, "-" * len(head)]
    for _, r in df.iterrows():
        cells = "".join(
            f"{r[c]:9.3f}" if isinstance(r[c], float) and math.isfinite(r[c]) else f"{'':>9}"
            for c in cols[2:]
        )
        lines.append(f"{r['design']:<16}{r['trial']!s:>6}{cells}")
    lines.append("(objectives: comfort = acc x90 / limit, handling = tyre x90 / static "
                 "deflection, force = x90 / limit; then each Table 3 x90 / limit)")
    return "\n".join(lines)
