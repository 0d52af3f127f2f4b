"""Study outputs: ``trials.csv``, ``pareto.csv``, ``gains.csv``, their units companions, and
the end-of-run summary table.

Numbers are written at full precision (read back, they are the floats the front was taken
of). Every CSV ``NAME.csv`` has a companion ``NAME.units.csv`` with one row per column of it:
``column, unit, description`` (``-`` for a dimensionless number or a label), and for
``trials.csv`` and ``pareto.csv`` ``limit, limit_source``: the limit in force on the column's
value and where the scenario sets it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import optuna
import pandas as pd

from halfcar_tune.compute.augmented import DESCRIPTIONS, UNITS, VARIABLES
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.model.vehicle import STATES, static_deflection
from halfcar_tune.output.files import write_atomic
from halfcar_tune.study.problem.limits import LimitInForce, limits_in_force
from halfcar_tune.study.problem.objectives import OBJECTIVES, measure
from halfcar_tune.study.problem.robustness_terms import ROBUST_COLUMNS as ROBUST_COLUMN_DOCS
from halfcar_tune.study.tables.results import pareto_frame, row_design, trials_frame

if TYPE_CHECKING:
    from halfcar_tune.study.views.report_data import ReportDesign

__all__ = [
    "column_units",
    "design_options",
    "gain_unit",
    "gains_frame",
    "summary_frame",
    "summary_text",
    "variable_legend",
    "weights_argument",
    "weights_file_name",
    "write_csv_with_units",
    "write_gain_weights",
    "write_gains_csv",
    "write_study_csvs",
    "write_trial_csvs",
]

SHORT_LEGEND = (
    "x body bounce, theta body pitch, xp1/xp2 driver/rear passenger seat displacement, "
    "xt1/xt2 front/rear axle absolute displacement (not tyre deflection), xp1_acc/xp2_acc "
    "seat accelerations, f1/f2 actuator forces; tyre1/tyre2 are the tyre deflections, "
    "travel1/travel2 the suspension travels")
"""The variables in one line (the run summary's footnote)."""

OBJECTIVE_DESCRIPTIONS = {
    "comfort": "passenger-acceleration x90 / acceleration limit, the larger seat "
               "(raw, or ISO 2631-1 Wk-weighted: the study's comfort measure)",
    "handling": "tyre-deflection x90 / static tyre deflection, the larger wheel (below 1 "
                "the tyre keeps contact with 90 % probability)",
    "force": "actuator-force x90 / force limit, the larger actuator",
    "score": "penalty score: comfort + 10 sum(max(0, x90/limit - 1)^2), + 2 if infeasible",
}
"""What each objective is (all dimensionless and minimised)."""


# ----------------------------------------------------------------------------- legend
def variable_legend() -> list[tuple[str, str, str]]:
    """``(name, unit, description)`` of every response of
    :data:`~halfcar_tune.compute.augmented.VARIABLES`."""
    return [(v, UNITS[v], DESCRIPTIONS[v]) for v in VARIABLES]


def gain_unit(state: str) -> str:
    """Unit of a gain from ``state`` to a force (``u = -K x``)."""
    base = state.removesuffix("_dot")
    per = "rad" if base == "theta" else "m"
    return f"N s/{per}" if state.endswith("_dot") else f"N/{per}"


def column_units(columns: Iterable[str],
                 limits: Mapping[str, LimitInForce] | None = None) -> pd.DataFrame:
    """The units companion of a table with these columns: ``column, unit, description``,
    and with ``limits`` (:func:`~halfcar_tune.study.problem.limits.limits_in_force`) ``limit,
    limit_source``: the limit in force on the column's value (``0.2`` a maximum, ``min
    0.05`` a least value, ``±450`` a bound on the magnitude; empty where none) and where the
    scenario sets it.

    Raises
    ------
    KeyError
        A column this module does not know (a bug: every written column has a unit).
    """
    known: dict[str, tuple[str, str]] = {
        "number": ("-", "trial number"),
        "trial": ("-", "trial number in the study (empty for the paper's designs)"),
        "state": ("-", "Optuna trial state (COMPLETE, FAIL, ...)"),
        "feasible": ("-", "every limit within bounds and not failed in time domain: "
                          "linear_feasible and verified not fail (True/False)"),
        "linear_feasible": ("-", "every limit of the scenario met by the covariance: Table 3 "
                                 "and the buildability limits (True/False)"),
        "min_damping": ("-", "least damping ratio of the closed-loop modes (A - B K; for a "
                             "sampled LQG controller, of its regulator's sampled modes, "
                             "ln(z) / T of Phi - Gam K)"),
        "gain_position": ("N/m", "largest |K| entry over the displacement states (N/rad for "
                                 "pitch; for an LQG controller, of its regulator's static gain "
                                 "on the plant state)"),
        "gain_rate": ("N s/m", "largest |K| entry over the rate states (N s/rad for pitch)"),
        "step_force_f1": ("N", "steady front force after the road step under both wheels "
                               "([buildable] step_height, else 0.05 m)"),
        "step_force_f2": ("N", "steady rear force after the road step under both wheels"),
        "noise_force_f1": ("N", "front force s.d. from sensor noise on every state "
                                "([buildable] position_noise, rate_noise)"),
        "noise_force_f2": ("N", "rear force s.d. from sensor noise on every state"),
        **ROBUST_COLUMN_DOCS,
        "verified": ("-", "time-domain verdict with the car's nonlinearities: pass, fail or "
                          "empty (not simulated)"),
        "verify_reasons": ("-", "what failed in time domain (verified = fail)"),
        "fail_reason": ("-", "why the design could not be computed (FAIL trials)"),
        "weighting": ("-", "the design's weights: bryson (the ten w_ columns, Bryson's "
                           "rule) or gain (a 2 x 12 gain searched directly, weighted by its "
                           "matched Q = K'RK, N = K'R: docs/search.md)"),
        "design_gain": ("-", "a gain design's K [N per state unit, rows f1, f2, columns the "
                             "12 plant states] and R [1/N^2] as JSON (empty: bryson)"),
        "weights_file": ("-", "a gain design's weights file, relative to this folder "
                              "(evaluate, verify, controller --weights-file)"),
        "refined_from": ("-", "trial number a local refinement started from (empty: sampled, "
                               "or the screened gain task's design, from random starts)"),
        "refine_kind": ("-", "objective a local refinement minimised (empty: sampled)"),
        "evaluations": ("-", "design evaluations the trial cost (a refinement: its solver's)"),
        "design": ("-", "the design's label in the report"),
        "method": ("-", "design method: cm or adm"),
        "actuator": ("-", "the force of this row of K: f1 (front) or f2 (rear)"),
        **{k: ("-", v) for k, v in OBJECTIVE_DESCRIPTIONS.items()},
        **{f"w_{n}": ("-", f"weight of {n} (Bryson's rule: divided by the square of its "
                           "Table 3 limit)") for n in TABLE3_VARIABLES},
        **{f"x90_{v}": (UNITS[v], f"90 % bound of {DESCRIPTIONS[v]}") for v in VARIABLES},
        **{s: (gain_unit(s), f"gain from {s} to the force of the row (u = -K x)")
           for s in STATES},
    }
    rows = [(c, *(known[c] if c in known else _condition_unit(c))) for c in columns]
    frame = pd.DataFrame(rows, columns=["column", "unit", "description"])
    if limits is not None:
        found = [limits.get(_limited_value(c)) for c in frame["column"]]
        frame["limit"] = [lim.text if lim else "" for lim in found]
        frame["limit_source"] = [lim.source if lim else "" for lim in found]
    return frame


def _limited_value(column: str) -> str:
    """The name :func:`~halfcar_tune.study.problem.limits.limits_in_force` gives the value of
    a column: ``x90_<v>`` and ``<condition>:x90_<v>`` are ``<v>``; a gain column its name."""
    if ":x90_" in column:
        return column.partition(":x90_")[2]
    return column.removeprefix("x90_")


def _condition_unit(column: str) -> tuple[str, str]:
    """Unit and description of a column of a study with operating conditions
    (:func:`~halfcar_tune.study.tables.results.condition_columns`); KeyError for anything else."""
    if column.startswith("worst_") and column[6:] in OBJECTIVES:
        return "-", f"the operating condition where {column[6:]} is worst"
    cond, sep, rest = column.partition(":x90_")
    if sep and rest in UNITS:
        return UNITS[rest], f"90 % bound of {DESCRIPTIONS[rest]} on condition {cond}"
    raise KeyError(column)


def write_csv_with_units(frame: pd.DataFrame, path: Path,
                         limits: Mapping[str, LimitInForce] | None = None
                         ) -> tuple[Path, Path]:
    """Write ``frame`` to ``path`` and its units companion beside it (``NAME.units.csv``,
    with the ``limits`` in force if given: :func:`column_units`), each whole or not at all;
    return both paths.

    Numbers are written at full precision (the shortest text that reads back as the same
    float): rounded, the rows of a Pareto front taken before the rounding can dominate one
    another as written."""
    units = path.with_name(f"{path.stem}.units.csv")
    return (_write_csv(frame, path),
            _write_csv(column_units(frame.columns, limits), units))


def _write_csv(frame: pd.DataFrame, path: Path, float_format: str | None = None) -> Path:
    return write_atomic(path, lambda tmp: frame.to_csv(tmp, index=False,
                                                       float_format=float_format))


def write_trial_csvs(trials: pd.DataFrame, front: pd.DataFrame, out: Path,
                     limits: Mapping[str, LimitInForce] | None = None) -> list[Path]:
    """Write ``trials.csv`` and ``pareto.csv`` with their units companions into ``out``
    (each with the ``limits`` in force on its columns, if given); return the four paths
    (trials, its units, pareto, its units).

    Raises
    ------
    OutputError
        A file cannot be written (the message names it).
    """
    files = write_gain_weights(trials, out)
    trials, front = (_with_weights_file(f, files) for f in (trials, front))
    return [*write_csv_with_units(trials, out / "trials.csv", limits),
            *write_csv_with_units(front, out / "pareto.csv", limits)]


WEIGHTS_FOLDER = "weights"
"""The folder of the gain designs' weights files, beside ``trials.csv``."""


def weights_file_name(trial: int) -> str:
    """The weights file of gain trial ``trial``, relative to the output folder."""
    return f"{WEIGHTS_FOLDER}/trial-{int(trial):04d}.json"


def write_gain_weights(trials: pd.DataFrame, out: Path) -> dict[int, str]:
    """Write the weights file (:mod:`~halfcar_tune.output.weights_file`) of every gain
    design of ``trials`` (:func:`~halfcar_tune.study.tables.results.trials_frame`) into
    ``out/weights``; return trial number -> its path relative to ``out``.

    Raises
    ------
    OutputError
        A file cannot be written; StudyError, a stored gain is not valid.
    """
    from halfcar_tune.output.weights_file import write_weights_file
    from halfcar_tune.study.tables.results import row_design

    files: dict[int, str] = {}
    if "weighting" not in trials:
        return files
    for _, row in trials[trials["weighting"] == "gain"].iterrows():
        spec = row_design(row)
        assert isinstance(spec, GainSpec)
        name = weights_file_name(int(row["number"]))
        write_weights_file(out / name, spec, {"trial": int(row["number"])})
        files[int(row["number"])] = name
    return files


def _with_weights_file(frame: pd.DataFrame, files: Mapping[int, str]) -> pd.DataFrame:
    """``frame`` with the column ``weights_file`` after ``design_gain`` (empty for a
    Bryson design)."""
    if "design_gain" not in frame:
        return frame
    out = frame.copy()
    out.insert(int(out.columns.get_loc("design_gain")) + 1, "weights_file",
               [files.get(int(n), "") for n in out["number"]])
    return out


def write_study_csvs(study: optuna.Study, out: Path) -> tuple[Path, Path, pd.DataFrame]:
    """Write ``trials.csv`` and ``pareto.csv`` (and their units companions) into ``out``,
    each whole or not at all; return the paths of the two tables and the trials.

    Raises
    ------
    OutputError
        A file cannot be written (the message names it).
    """
    trials = trials_frame(study)
    paths = write_trial_csvs(trials, pareto_frame(trials), out, study_limits(study))
    return paths[0], paths[2], trials


def study_limits(study: optuna.Study) -> dict[str, LimitInForce] | None:
    """The limits in force on a study's designs, from the scenario its stored model
    rebuilds; None when it cannot be rebuilt (an old study of a scenario not bundled)."""
    from halfcar_tune.errors import StudyError
    from halfcar_tune.study.store.opening import study_scenario

    try:
        return limits_in_force(study_scenario(study))
    except StudyError:
        return None


# ----------------------------------------------------------------------------- weights and gains
def weights_argument(weights: Weights) -> str:
    """The value of ``--weights`` that gives exactly ``weights``: ``x=...,theta=...,...``,
    each weight in the shortest form that reads back as the same float."""
    return ",".join(f"{k}={v!r}" for k, v in weights.as_dict().items())


def design_options(method: str, weights: Weights | GainSpec | None,
                   trial: int | None = None, folder: str | None = None) -> str:
    """``--method M --weights ...``: the options of ``halfcar-tune evaluate`` (or
    ``crosscheck``) that rebuild a design; ``--method passive`` for the passive design;
    ``--weights-file [folder/]weights/trial-<n>.json`` for a gain design of trial
    ``trial`` (``folder``: the output folder the CSVs are in)."""
    if weights is None:
        return f"--method {method}"
    if isinstance(weights, GainSpec):
        if trial is None:
            return "--weights-file FILE"
        name = weights_file_name(trial)
        return f"--weights-file {Path(folder) / name if folder else name}"
    return f"--method {method} --weights {weights_argument(weights)}"


def gains_frame(designs: Sequence[ReportDesign]) -> pd.DataFrame:
    """The gains ``K`` (``u = -K x``) of the designs with weights: columns ``design, trial,
    method, actuator`` and one per state of :data:`~halfcar_tune.model.vehicle.STATES`, two
    rows per design (``actuator`` ``f1``, then ``f2``)."""
    rows = []
    for d in designs:
        if d.weights is None:
            continue
        for i, force in enumerate(("f1", "f2")):
            rows.append({"design": d.label, "trial": d.trial, "method": d.method,
                         "actuator": force,
                         **{s: float(d.gain[i, j]) for j, s in enumerate(STATES)}})
    frame = pd.DataFrame(rows, columns=["design", "trial", "method", "actuator", *STATES])
    return frame.astype({"trial": "Int64"})


def write_gains_csv(designs: Sequence[ReportDesign], out: Path) -> tuple[Path, Path]:
    """Write ``gains.csv`` (full precision) and ``gains.units.csv`` into ``out``."""
    frame = gains_frame(designs)
    path = out / "gains.csv"
    units = out / "gains.units.csv"
    return (write_atomic(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.17g")),
            _write_csv(column_units(frame.columns), units))


# ----------------------------------------------------------------------------- run summary
def summary_frame(trials: pd.DataFrame, plant: Plant, method: str, comfort: str
                  ) -> pd.DataFrame:
    """The paper's Table 5 design beside the best feasible trial of each objective.

    Columns: ``design, trial``, the objectives, ``x90 / limit`` per Table 3 variable,
    ``w_<name>`` the ten weights, ``weighting`` and ``design_gain`` (a gain design's).
    ``attrs["static_tyre_deflection"]`` holds the static tyre deflections ``tyre1, tyre2``
    [m] that ``handling`` divides by, and ``attrs["method"]`` the method.
    """
    limits = plant.scenario.limits.as_dict()
    w0 = plant.scenario.weights
    base = measure(plant, method, w0, comfort=comfort)
    rows = [{"design": f"Table 5 {method.upper()}", "trial": "",
             **{k: getattr(base, k) for k in OBJECTIVES},
             **{v: base.x90[v] / limits[v] for v in TABLE3_VARIABLES},
             **{f"w_{n}": getattr(w0, n) for n in TABLE3_VARIABLES},
             "weighting": "bryson", "design_gain": ""}]
    feas = trials[trials["feasible"]]
    for k in OBJECTIVES:
        if feas.empty:
            continue
        best = feas.loc[feas[k].idxmin()]
        rows.append({"design": f"best {k}", "trial": int(best["number"]),
                     **{o: best[o] for o in OBJECTIVES},
                     **{v: best[f"x90_{v}"] / limits[v] for v in TABLE3_VARIABLES},
                     **{f"w_{n}": float(best[f"w_{n}"]) for n in TABLE3_VARIABLES},
                     **{c: best.get(c, "") for c in ("weighting", "design_gain")}})
    frame = pd.DataFrame(rows)
    static = static_deflection(plant.car)
    frame.attrs["static_tyre_deflection"] = {"tyre1": static["tyre1"],
                                             "tyre2": static["tyre2"]}
    frame.attrs["method"] = method
    frame.attrs["comfort"] = comfort
    return frame


def summary_text(df: pd.DataFrame) -> str:
    """The summary as an aligned text table (objectives, then x90/limit per variable), a
    legend of the variables with the static tyre deflections, and each design's options
    for ``halfcar-tune evaluate``."""
    cols = ["design", "trial", *OBJECTIVES, *TABLE3_VARIABLES]
    head = f"{'design':<16}{'trial':>6}" + "".join(f"{c:>9}" for c in cols[2:])
    lines = [head, "-" * len(head)]
    for _, r in df.iterrows():
        cells = "".join(
            f"{r[c]:9.3f}" if isinstance(r[c], float) and math.isfinite(r[c]) else f"{'':>9}"
            for c in cols[2:]
        )
        lines.append(f"{r['design']:<16}{r['trial']!s:>6}{cells}")
    static = df.attrs["static_tyre_deflection"]
    comfort = ("comfort = ISO 2631-1 Wk-weighted acc x90 / acc limit (feasibility: the raw "
               "xp1_acc, xp2_acc columns, as every Table 3 variable, within 1)"
               if df.attrs.get("comfort") == "wk" else "comfort = acc x90 / limit")
    lines.append(f"(objectives: {comfort}, handling = tyre x90 / static "
                 f"deflection ({static['tyre1']:.4f} m front, {static['tyre2']:.4f} m rear), "
                 "force = x90 / limit; then each Table 3 x90 / limit)")
    lines.append(f"({SHORT_LEGEND})")
    lines.append("weights (options of halfcar-tune evaluate or crosscheck):")
    method = df.attrs["method"]
    for _, r in df.iterrows():
        w = row_design(r)
        name = r["design"] + (f" #{r['trial']}" if r["trial"] != "" else "")
        trial = int(r["trial"]) if r["trial"] != "" else None
        lines.append(f"  {name:<20}{design_options(method, w, trial, df.attrs.get('out'))}")
    return "\n".join(lines)
