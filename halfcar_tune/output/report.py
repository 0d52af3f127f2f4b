"""The study report: ``report.md``, a self-contained ``report.html``, PNG plots and the CSVs.

The document is built once as typed blocks (:mod:`halfcar_tune.output.document`) and rendered
to Markdown and to HTML from them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import optuna
import pandas as pd

from halfcar_tune.compute.augmented import UNITS, VARIABLES
from halfcar_tune.compute.evaluate import Plant, evaluate_design, make_design, prepare
from halfcar_tune.errors import StudyError
from halfcar_tune.model.road import ISO8608_CLASSES, PAPER_TABLE1_CLASSES
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.output.document import (
    Block,
    BulletList,
    Code,
    Heading,
    Image,
    Paragraph,
    Span,
    Table,
    Text,
    render_html,
    render_markdown,
)
from halfcar_tune.output.files import write_atomic
from halfcar_tune.output.study_tables import write_study_csvs
from halfcar_tune.study.objectives import OBJECTIVES, measures_from_x90
from halfcar_tune.study.opening import study_scenario
from halfcar_tune.study.results import pareto_frame
from halfcar_tune.study.yardstick import cached_bound

__all__ = ["ChosenDesign", "build_report", "choose_designs", "knee_point", "report_numbers",
           "require_complete_trial"]


@dataclass(frozen=True)
class ChosenDesign:
    """A design shown in the report."""

    label: str
    trial: int | None
    weights: Weights
    x90: dict[str, float]
    objectives: dict[str, float]


def knee_point(front: pd.DataFrame) -> int:
    """Index (into ``front``) of the Pareto design nearest the ideal point, each objective
    normalised to [0, 1] over the front."""
    pts = front[list(OBJECTIVES)].to_numpy(dtype=float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return int(np.argmin(np.linalg.norm((pts - lo) / span, axis=1)))


def _from_row(label: str, row: pd.Series) -> ChosenDesign:
    return ChosenDesign(
        label=label, trial=int(row["number"]),
        weights=Weights(**{n: float(row[f"w_{n}"]) for n in TABLE3_VARIABLES}),
        x90={v: float(row[f"x90_{v}"]) for v in VARIABLES},
        objectives={k: float(row[k]) for k in OBJECTIVES},
    )


def choose_designs(front: pd.DataFrame) -> list[ChosenDesign]:
    """Best comfort, best handling, best force and the knee point of the Pareto front."""
    if front.empty:
        return []
    out = [_from_row(f"best {k}", front.loc[front[k].idxmin()]) for k in OBJECTIVES]
    out.append(_from_row("knee point", front.iloc[knee_point(front)]))
    return out


def _reference(plant: Plant, method: str, comfort: str) -> list[ChosenDesign]:
    out = []
    for label, m in (("passive", "passive"), ("Table 5 CM", "cm"), ("Table 5 ADM", "adm")):
        ev = evaluate_design(plant, make_design(plant, m))
        meas = measures_from_x90(plant, ev.x90, comfort=comfort)
        out.append(ChosenDesign(label, None, plant.scenario.weights, ev.x90,
                                {k: getattr(meas, k) for k in OBJECTIVES}))
    return out


def _cell(x: float, limit: float | None) -> str:
    if limit is None:
        return f"{x:.4g}"
    ok = x <= limit
    return f"{x:.4g} ({x / limit:.2f}) {'pass' if ok else 'FAIL'}"


def _x90_table(designs: list[ChosenDesign], limits: dict[str, float]) -> list[list[str]]:
    head = ["variable", "unit", "limit", *[d.label + (f" (#{d.trial})" if d.trial is not None
                                           else "") for d in designs]]
    rows = [head]
    for v in VARIABLES:
        lim = limits.get(v)
        rows.append([v, UNITS[v], f"{lim:g}" if lim else "",
                     *[_cell(d.x90[v], lim) for d in designs]])
    for k in OBJECTIVES:
        rows.append([k, "-", "", *[f"{d.objectives[k]:.4g}" for d in designs]])
    return rows


def _objective(i: int) -> Callable[[optuna.trial.FrozenTrial], float]:
    def target(t: optuna.trial.FrozenTrial) -> float:
        return float(t.values[i])

    return target


def _importances(study: optuna.Study, objectives: list[str]) -> dict[str, dict[str, float]]:
    from optuna.importance import PedAnovaImportanceEvaluator, get_param_importances

    out: dict[str, dict[str, float]] = {}
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if len(complete) < 10:
        return out
    import warnings

    for i, k in enumerate(objectives):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "low target values": intended
                out[k] = get_param_importances(
                    study, evaluator=PedAnovaImportanceEvaluator(),
                    target=_objective(i), normalize=True)
        except (RuntimeError, ValueError):
            continue
    return out


def _scenario_items(plant: Plant) -> tuple[tuple[Span, ...], ...]:
    s = plant.scenario
    v = s.vehicle
    road = s.road
    lim = s.limits.as_dict()
    return (
        (Text("Scenario "), Code(s.name), Text(": " + s.description)),
        (Text(f"Vehicle: body {v.m:g} kg, pitch inertia {v.I_p:g} kg m^2, seats {v.m_p1:g} and "
              f"{v.m_p2:g} kg, axles {v.m_t1:g} and {v.m_t2:g} kg; wheelbase "
              f"{v.wheelbase:.3f} m (b1 {v.b1:g} m, b2 {v.b2:g} m); seats at d1 {v.d1:g} m "
              f"and d2 {v.d2:g} m."),),
        (Text(f"Road: Gd(n0) = {road.gd_n0:.4g} m^3 at n0 = {road.n0:g} cycle/m (ISO 8608 "
              f"class {road.roughness_class(ISO8608_CLASSES)}; class "
              f"{road.roughness_class(PAPER_TABLE1_CLASSES)} of the paper's Table 1), lower "
              f"cut-off n00 = {road.n00:g} cycle/m, speed {road.speed:g} m/s; profile "
              f"standard deviation {road.std * 1e3:.3g} mm."),),
        (Text("Limits (Table 3, preset "), Code(s.limits_preset),
         Text("): " + ", ".join(f"{k} {val:g} {UNITS[k]}" for k, val in lim.items()) + ".")),
    )


def require_complete_trial(study: optuna.Study) -> None:
    """Raise :class:`StudyError` unless ``study`` holds a complete trial to report on."""
    if not study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        raise StudyError(f"study {study.study_name!r} has no complete trial: nothing to report")


def build_report(study: optuna.Study, out: Path, *, seed: int = 0,
                 duration: float = 60.0) -> list[Path]:
    """Write the report of a study into ``out``; return the files written.

    Every file is written whole or not at all. User-supplied text (the study name, the
    scenario's name and description, the study's attributes) is shown as text in both
    ``report.md`` and ``report.html``; the page inlines only the PNGs written here.

    Parameters
    ----------
    study : optuna.Study
        A study made by :func:`~halfcar_tune.study.search.tune`.
    out : Path
        Output folder (created if missing, but only once the study is known to hold a
        complete trial).
    seed : int
        Seed of the road of the time histories and the road PSD.
    duration : float
        Simulated time of the time histories [s].

    Returns
    -------
    list of Path
        ``report.md``, ``report.html``, the CSVs and the PNGs.

    Raises
    ------
    StudyError
        The study has no complete trial (nothing is written).
    OutputError
        A file cannot be written (the message names it and the reason).
    """
    from halfcar_tune.compute.evaluate import frequency_response
    from halfcar_tune.compute.simulate import simulate
    from halfcar_tune.output import plots

    require_complete_trial(study)
    attrs = study.user_attrs
    scenario = study_scenario(study)
    method = attrs.get("method", "adm")
    mode = attrs.get("mode", "pareto")
    comfort = attrs.get("comfort", "raw")
    plant = prepare(scenario)
    trials_csv, pareto_csv, trials = write_study_csvs(study, out)
    front = pareto_frame(trials)
    chosen = choose_designs(front)
    refs = _reference(plant, method, comfort)
    limits = plant.scenario.limits.as_dict()
    name = study.study_name
    files = [trials_csv, pareto_csv]

    # plots
    marks = {d.label: tuple(d.objectives[k] for k in OBJECTIVES) for d in refs[1:]}
    files.append(plots.pareto_figure(trials, front, marks, out / "pareto.png",
                                     title=f"{name}: Pareto front (log axes)"))
    hist_objs = [*OBJECTIVES, *(["score"] if mode == "penalty" else [])]
    files.append(plots.history_figure(trials, hist_objs, out / "history.png",
                                      title=f"{name}: optimisation history"))
    imp = _importances(study, list(OBJECTIVES) if mode == "pareto" else ["score"])
    if imp:
        files.append(plots.importance_figure(imp, out / "importance.png",
                                             title=f"{name}: weight importances"))
    # the design shown in time and frequency: the search's best comfort
    pick = next((d for d in chosen if d.label == "best comfort"), None)
    rng_seed = int(np.random.default_rng(seed).integers(2**63))
    sims = {}
    designs_for_sim = [("passive", make_design(plant, "passive")),
                       ("Table 5 ADM", make_design(plant, "adm"))]
    if pick is not None:
        designs_for_sim.append((f"best comfort #{pick.trial}", make_design(plant, method,
                                                                            pick.weights)))
    for label, d in designs_for_sim:
        sims[label] = simulate(plant, d, duration=duration, rng=np.random.default_rng(rng_seed))
    body = ["x", "theta", "xp1_acc", "xp2_acc", "tyre1", "tyre2", "f1", "f2"]
    files.append(plots.time_history_figure(
        sims, body, out / "time_histories.png",
        title="Time histories on one seeded road: passive (dotted), Table 5 ADM (solid), "
              "best comfort (dashed)"))
    from scipy.signal import welch

    from halfcar_tune.model.road import generate_profile

    road = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=1000.0, dt=0.01, rng=np.random.default_rng(rng_seed))
    dx = road.speed * road.dt
    n, pxx = welch(road.y1, fs=1 / dx, nperseg=2**12)
    files.append(plots.road_psd_figure(n, pxx, plant.scenario.road.spatial_psd(n),
                                       ISO8608_CLASSES, out / "road_psd.png",
                                       title=f"Generated road, {road.y1.size * dx / 1e3:.0f} km"))
    f = np.geomspace(0.1, 50, 600)
    responses = {label: frequency_response(plant.car, plant.scenario.road, d.K, f)
                 for label, d in designs_for_sim if label != "Table 5 ADM"}
    files.append(plots.frequency_response_figure(
        f, responses, out / "frequency_response.png",
        title="Passenger acceleration per unit front-wheel road height"))

    # the document
    bound = cached_bound(plant) if comfort == "raw" else None
    feas = trials[trials["feasible"]]
    best = float(feas["comfort"].min()) if not feas.empty else math.nan
    counts = trials["state"].value_counts().to_dict()
    if bound and bound["feasible"]:
        yardstick = (
            f"No linear state feedback, even one that also sees the road, reaches a comfort "
            f"below {bound['comfort']:.4g} (LMI bound, status {bound['status']}). The best "
            f"feasible comfort found here, {best:.4g}, is {best / bound['comfort']:.3f} times "
            "the bound.")
        yard_spans: tuple[Span, ...] = (Text(yardstick),)
    elif bound:
        yard_spans = (Text("The LMI programme is infeasible: no linear state feedback meets "
                           "every limit of this scenario."),)
    else:
        yard_spans = (Text("The bound has not been computed for this scenario: run "),
                      Code("halfcar-tune bound"),
                      Text(" (it is then cached and shown here)."))
    alts = {"pareto.png": "Pareto front", "history.png": "Optimisation history",
            "importance.png": "Weight importances", "time_histories.png": "Time histories",
            "road_psd.png": "Road PSD", "frequency_response.png": "Frequency response"}
    figures = [p for p in files if p.suffix == ".png"]
    blocks: list[Block] = [
        Heading(1, (Text("Study "), Code(name))),
        Paragraph((Text(
            f"Method {method.upper()}, mode {mode}, comfort measure {comfort}; "
            f"{counts.get('COMPLETE', 0)} complete trials ({len(feas)} feasible), "
            f"{counts.get('FAIL', 0)} failed; Pareto front {len(front)} designs."),)),
        Heading(2, (Text("Scenario"),)),
        BulletList(_scenario_items(plant)),
        Heading(2, (Text("90 % bounds of the paper's designs and four Pareto designs"),)),
        Paragraph((Text(
            "Each cell: x90 (ratio to its Table 3 limit) pass/FAIL. Objectives: comfort = "
            "passenger-acceleration x90 / limit, handling = tyre-deflection x90 / static "
            "deflection, force = force x90 / limit (all minimised)."),)),
        Table(tuple(tuple(r) for r in _x90_table(refs + chosen, limits))),
        Heading(2, (Text("The LMI yardstick"),)),
        Paragraph(yard_spans),
        Heading(2, (Text("Plots"),)),
        *(Image(p, alts[p.name]) for p in figures),
        Paragraph((Text("Files: "), Code("trials.csv"), Text(" (every trial), "),
                   Code("pareto.csv"), Text(" (the feasible Pareto front)."))),
    ]
    md = write_atomic(out / "report.md", lambda tmp: tmp.write_text(
        render_markdown(blocks), encoding="utf-8"))
    page_text = render_html(blocks, title=name, written=frozenset(figures))
    page = write_atomic(out / "report.html", lambda tmp: tmp.write_text(
        page_text, encoding="utf-8"))
    return [md, page, *files]


def report_numbers(md: str) -> list[str]:
    """Every numeric token in a report (for the tests)."""
    return re.findall(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", md)

