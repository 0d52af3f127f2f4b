"""The study report: ``report.md``, a self-contained ``report.html``, PNG plots and the CSVs.

:func:`build_report` is the recipe:
:func:`~halfcar_tune.study.views.report_data.collect_report_data`
computes everything the report shows (in the study layer), then :func:`write_report` renders
it: the CSVs (:func:`write_tables`), the plots (:func:`draw_figures`) and the document, built
once as typed blocks (:func:`report_blocks`, :mod:`halfcar_tune.output.document`) and rendered
to Markdown and to HTML from them. Each renderer works on a
:class:`~halfcar_tune.study.views.report_data.ReportData` alone.

Longer than 600 lines because every section of the report is rendered here from the one
:class:`~halfcar_tune.study.views.report_data.ReportData`; the figures are in ``plots.py``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import optuna

from halfcar_tune.compute.augmented import UNITS, VARIABLES
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.model.road import ISO8608_CLASSES, PAPER_TABLE1_CLASSES
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.model.vehicle import STATES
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
from halfcar_tune.output.report_sensors import sensor_blocks
from halfcar_tune.output.study_tables import (
    OBJECTIVE_DESCRIPTIONS,
    design_options,
    gain_unit,
    variable_legend,
    write_gains_csv,
    write_trial_csvs,
)
from halfcar_tune.study.problem.limits import LimitInForce, limits_in_force
from halfcar_tune.study.problem.objectives import OBJECTIVES
from halfcar_tune.study.verification.verify import FINAL_WINDOW, SETTLING_BAND, Verification
from halfcar_tune.study.views.report_data import (
    HISTORY_SETTLE,
    ReportData,
    ReportDesign,
    VerificationView,
    collect_report_data,
    require_complete_trial,
)
from halfcar_tune.study.views.robust_view import RobustDesignView, RobustView

__all__ = ["FIGURES", "TIME_HISTORY_VARIABLES", "build_report", "draw_figures",
           "report_blocks", "report_numbers", "require_complete_trial",
           "robust_design_table", "robust_summary_table", "verification_events_table",
           "verification_hardware_table", "verification_x90_table", "write_report",
           "write_tables"]

FIGURES = {"conditions.png": "x90 / limit on every operating condition",
           "pareto.png": "Pareto front", "history.png": "Optimisation history",
           "hypervolume.png": "Hypervolume history",
           "importance.png": "Weight importances", "time_histories.png": "Time histories",
           "event.png": "A road event with the car's nonlinearities",
           "road_psd.png": "Road PSD", "frequency_response.png": "Frequency response",
           "disk_margin.png": "Disk margin over frequency"}
"""The report's plots, by file name, with their alternative text."""
TIME_HISTORY_VARIABLES = ("x", "theta", "xp1_acc", "xp2_acc", "tyre1", "tyre2", "travel1",
                          "travel2", "f1", "f2")
"""The responses of the time-history plot, one panel each."""
EVENT_VARIABLES = ("xp1_acc", "xp2_acc", "f1", "f2")
"""The responses of the road-event plot: the seat accelerations and the exerted forces."""
EVENT_WINDOW = 5.0
"""Seconds of the road-event plot, from the start of its flat lead-in."""


def build_report(study: optuna.Study, out: Path, *, seed: int = 0,
                 duration: float = 60.0) -> list[Path]:
    """Write the report of a study into ``out``; return the files written.

    Every file is written whole or not at all. User-supplied text (the study name, the
    scenario's name and description, the study's attributes) is shown as text in both
    ``report.md`` and ``report.html``; the page inlines only the PNGs written here.

    Parameters
    ----------
    study : optuna.Study
        A study made by :func:`~halfcar_tune.study.engine.search.tune`.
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
        ``report.md``, ``report.html``, the CSVs with their units companions, and the PNGs.

    Raises
    ------
    StudyError
        The study has no complete trial (nothing is written).
    OutputError
        A file cannot be written (the message names it and the reason).
    """
    return write_report(collect_report_data(study, seed=seed, duration=duration), out)


def write_report(data: ReportData, out: Path) -> list[Path]:
    """Render ``data`` into ``out``: the CSVs, the plots, ``report.md`` and ``report.html``
    (in that order); return ``[report.md, report.html, *CSVs, *PNGs]``."""
    tables = write_tables(data, out)
    figures = draw_figures(data, out)
    blocks = report_blocks(data, figures)
    md = write_atomic(out / "report.md", lambda tmp: tmp.write_text(
        render_markdown(blocks), encoding="utf-8"))
    page_text = render_html(blocks, title=data.study_name, written=frozenset(figures))
    page = write_atomic(out / "report.html", lambda tmp: tmp.write_text(
        page_text, encoding="utf-8"))
    return [md, page, *tables, *figures]


def write_tables(data: ReportData, out: Path) -> list[Path]:
    """``trials.csv``, ``pareto.csv`` and ``gains.csv``, each with its ``.units.csv``."""
    return [*write_trial_csvs(data.trials, data.front, out, limits_in_force(data.scenario)),
            *write_gains_csv(data.designs, out)]


def _saturation(data: ReportData) -> dict[str, float]:
    """``f1, f2`` -> the actuator's force limit [N] of the time histories' simulations."""
    runs = [*data.time_histories.values(),
            *(data.events.runs.values() if data.events is not None else ())]
    if not runs:
        return {}
    fmax = runs[0].hardware.max_force
    return {"f1": fmax[0], "f2": fmax[1]}


def draw_figures(data: ReportData, out: Path) -> list[Path]:
    """Every plot of the report (those of :data:`FIGURES` that have data)."""
    from halfcar_tune.output import plots

    name = data.study_name
    marks = {d.label: tuple(d.objectives[k] for k in OBJECTIVES) for d in data.references[1:]}
    files = []
    if data.robust is not None:
        files.append(plots.conditions_figure(
            {d.label: d.ratios for d in data.robust.designs}, data.robust.conditions,
            TABLE3_VARIABLES, out / "conditions.png",
            title=f"{name}: x90 / limit of each design (made on the nominal plant) on every "
                  "operating condition"))
    files += [plots.pareto_figure(data.trials, data.front, marks, out / "pareto.png",
                                 title=f"{name}: Pareto front (log axes)",
                                 comfort=data.comfort)]
    hist_objs = [*OBJECTIVES, *(["score"] if data.mode == "penalty" else [])]
    files.append(plots.history_figure(data.trials, hist_objs, out / "history.png",
                                      title=f"{name}: optimisation history",
                                      comfort=data.comfort))
    if data.hypervolume is not None and len(data.hypervolume):
        done = data.trials[data.trials["state"] == "COMPLETE"].sort_values("number")
        refined = done["refine_kind"].notna() if "refine_kind" in done else None
        files.append(plots.hypervolume_figure(
            done["number"].to_numpy(), data.hypervolume,
            None if refined is None else refined.to_numpy(dtype=bool), out / "hypervolume.png",
            title=f"{name}: hypervolume of the feasible front"))
    if data.importances:
        files.append(plots.importance_figure(data.importances, out / "importance.png",
                                             title=f"{name}: weight importances"))
    limits = data.scenario.limits.as_dict()
    saturation = _saturation(data)
    files.append(plots.time_history_figure(
        data.time_histories, TIME_HISTORY_VARIABLES, out / "time_histories.png",
        title="With the car's nonlinearities, one seeded road: passive (dotted), Table 5 "
              "ADM (solid), best comfort (dashed)",
        saturation=saturation,
        limits={v: limits[v] for v in TIME_HISTORY_VARIABLES if v in limits}))
    if data.events is not None:
        ev = data.events
        files.append(plots.time_history_figure(
            ev.runs, EVENT_VARIABLES, out / "event.png", window=EVENT_WINDOW,
            title=f"{ev.event.label()} at {ev.speed:g} m/s: passive (dotted), Table 5 ADM "
                  "(solid), best comfort (dashed)", saturation=saturation))
    if data.verification is not None:
        from halfcar_tune.output.report_robust_loop import disk_margin_curves

        curves = disk_margin_curves(data.verification.results)
        if curves:
            files.append(plots.disk_margin_figure(
                curves, out / "disk_margin.png",
                limit=data.scenario.robustness.min_disk_margin,
                title="Balanced multi-loop disk margin at the actuator inputs"))
    files.append(plots.road_psd_figure(data.road_spectrum, ISO8608_CLASSES,
                                       out / "road_psd.png", title="Generated road"))
    files.append(plots.frequency_response_figure(
        data.responses.f, data.responses.responses, out / "frequency_response.png",
        title="Passenger acceleration per unit front-wheel road height: passive (dotted), "
              "Table 5 ADM (solid), best comfort (dashed)"))
    return files


# ----------------------------------------------------------------------------- the document
def _cell(x: float, limit: LimitInForce | None) -> str:
    if limit is None:
        return f"{x:.4g}"
    return f"{x:.4g} ({limit.ratio(x):.2f}) {'pass' if limit.holds(x) else 'FAIL'}"


GAIN_ROWS = {"min_damping": "-", "gain_position": "N/m", "gain_rate": "N s/m",
             "step_force_f1": "N", "step_force_f2": "N", "noise_force_f1": "N",
             "noise_force_f2": "N"}
"""The gain measures of :func:`x90_table`, with their units (``gain_position`` and
``gain_rate`` are N/rad and N s/rad where the pitch entry is the largest)."""


def x90_table(designs: Sequence[ReportDesign], limits: Mapping[str, LimitInForce]) -> Table:
    """Every response of every design: x90 (ratio to its limit) pass/FAIL, then the
    objectives, then the gain measures (:data:`GAIN_ROWS`, as in ``trials.csv``); every row
    with a limit in force (``limits``,
    :func:`~halfcar_tune.study.problem.limits.limits_in_force`: Table 3, travel, tyre, the
    saturation cap on a force, damping, step force, noise force) shows it and a verdict."""
    rows = [("variable", "unit", "limit", *[d.name for d in designs])]
    for v in VARIABLES:
        lim = limits.get(v)
        rows.append((v, UNITS[v], lim.text if lim else "",
                     *[_cell(d.x90[v], lim) for d in designs]))
    for k in OBJECTIVES:
        rows.append((k, "-", "", *[f"{d.objectives[k]:.4g}" for d in designs]))
    for k, unit in GAIN_ROWS.items():
        lim = limits.get(k)
        rows.append((k, unit, lim.text if lim else "",
                     *[_cell(d.gain_measures[k], lim) if k in d.gain_measures
                       else "" for d in designs]))
    return Table(tuple(rows))


def _step_height(data: ReportData) -> float:
    from halfcar_tune.study.problem.objectives import STEP_HEIGHT_SHOWN

    return data.scenario.buildable.step_height or STEP_HEIGHT_SHOWN


def weights_table(designs: Sequence[ReportDesign]) -> Table:
    """The ten Table 5 weights of every design that has them (4 significant digits; a gain
    design has its matched weighting instead, in its weights file)."""
    shown = [d for d in designs if isinstance(d.weights, Weights)]
    rows = [("weight", *[d.name for d in shown])]
    for n in TABLE3_VARIABLES:
        rows.append((n, *[f"{getattr(d.weights, n):.4g}" for d in shown]))
    return Table(tuple(rows))


def gains_table(designs: Sequence[ReportDesign]) -> Table:
    """``K`` of ``u = -K x`` of every design with weights, a row per force."""
    rows = [("design", "actuator", *[f"{s} [{gain_unit(s)}]" for s in STATES])]
    for d in designs:
        if d.weights is None:
            continue
        for i, force in enumerate(("f1", "f2")):
            rows.append((d.name, force, *[f"{k:.4g}" for k in d.gain[i]]))
    return Table(tuple(rows), left=(0, 1))


def _scenario_items(data: ReportData) -> tuple[tuple[Span, ...], ...]:
    s = data.scenario
    v = s.vehicle
    road = s.road
    lim = s.limits.as_dict()
    st = data.static_tyre_deflection
    return (
        (Text("Scenario "), Code(s.name), Text(": " + s.description)),
        (Text(f"Vehicle: body {v.m:g} kg, pitch inertia {v.I_p:g} kg m^2, seats {v.m_p1:g} and "
              f"{v.m_p2:g} kg, axles {v.m_t1:g} and {v.m_t2:g} kg; wheelbase "
              f"{v.wheelbase:.3f} m (b1 {v.b1:g} m, b2 {v.b2:g} m); seats at d1 {v.d1:g} m "
              f"and d2 {v.d2:g} m."),),
        (Text(f"Static tyre deflections under gravity: {st['tyre1']:.4f} m (front) and "
              f"{st['tyre2']:.4f} m (rear); handling divides each tyre's deflection x90 by "
              "these."),),
        (Text(f"Road: Gd(n0) = {road.gd_n0:.4g} m^3 at n0 = {road.n0:g} cycle/m (ISO 8608 "
              f"class {road.roughness_class(ISO8608_CLASSES)}; class "
              f"{road.roughness_class(PAPER_TABLE1_CLASSES)} of the paper's Table 1), lower "
              f"cut-off n00 = {road.n00:g} cycle/m, speed {road.speed:g} m/s; profile "
              f"standard deviation {road.std * 1e3:.3g} mm."),),
        (Text("Limits (Table 3, preset "), Code(s.limits_preset),
         Text("): " + ", ".join(f"{k} {val:g} {UNITS[k]}" for k, val in lim.items()) + ".")),
    )


def _yardstick(data: ReportData) -> tuple[Span, ...]:
    """The bound paragraph: the one place that reads the bound's fields. It begins with how
    each cached figure was checked (or that it failed and was recomputed)."""
    from halfcar_tune.output.ladder import ORDER_TOLERANCE

    notes = "".join(f"{n[0].upper()}{n[1:]}. " for n in data.yardstick_notes)
    bound = data.bound
    best = data.best_feasible_comfort

    def order(low: float, high: float) -> str:
        return "<=" if low <= high * (1 + ORDER_TOLERANCE) else "> (out of order!)"

    if bound is not None and bound.feasible:
        ratio = (f"The best feasible comfort found here, {best:.4g}, is "
                 f"{best / bound.comfort:.3f} times the bound." if math.isfinite(best)
                 else "No trial of this study is feasible.")
        direct = data.direct
        ladder = ""
        if direct is not None and direct.status == "feasible" and math.isfinite(best):
            ladder = (
                f" The ladder: LMI bound {bound.comfort:.5g} {order(bound.comfort, direct.comfort)}"
                f" direct-gain optimum "
                f"{direct.comfort:.5g} ({direct.comfort / bound.comfort:.3f} x the bound: "
                "the 2 x 12 gain on the plant states optimised directly, as systune tunes a "
                f"fixed-structure controller, slowest decay {-direct.spectral_abscissa:.3g}"
                f" 1/s) {order(direct.comfort, best)} best design of the search {best:.5g} "
                f"({best / bound.comfort:.3f} x). " + _rungs(data))
        caps = ""
        t3 = data.table3_bound
        if t3 is not None and t3.feasible:
            caps = (" (This bound holds the Table 3 limits and the scenario's x90 caps; with "
                    f"the Table 3 limits alone it is {t3.comfort:.5g}"
                    + (f"; the best design is {best / t3.comfort:.3f} times it" if
                       math.isfinite(best) else "") + ".)")
        name = "LMI bound with the x90 caps" if caps else "LMI bound"
        return (Text(
            notes + f"No linear state feedback, even one that also sees the road, reaches a "
            f"comfort below {bound.comfort:.4g} ({name}, status {bound.status}). " + ratio
            + caps + ladder),)
    if bound is not None:
        return (Text(notes + "The LMI programme is infeasible: no linear state feedback meets "
                     "every limit of this scenario."),)
    if data.comfort == "wk":
        return (Text(notes + "No LMI bound exists for the Wk-weighted comfort measure here: "
                     "the bound is computed on the raw accelerations only."),)
    return (Text(notes + "The bound has not been computed for this scenario: run "),
            Code("halfcar-tune bound"), Text(" (it is then cached and shown here)."))


def _rungs(data: ReportData) -> str:
    """What limits each rung of the state-feedback ladder holds, and so what its gaps
    measure (:func:`~halfcar_tune.study.engine.runner.ladder_limits_note`)."""
    b = data.scenario.buildable
    if not b.any:
        return ("Every rung holds the same limits (Table 3): the first gap is what seeing the "
                "road would add; the second what the weight parametrisation (and the search) "
                "cost.")
    from halfcar_tune.study.engine.runner import ladder_limits_note

    held = [f"{k} {v:g}" for k, v in b.as_dict().items()
            if v is not None and k not in ("position_noise", "rate_noise")]
    note = ladder_limits_note(data.scenario)
    return (f"Which limits each rung holds: {note}; the scenario's limits are "
            f"{', '.join(held)}. So the first gap is at most what seeing the road and the "
            "limits the bound relaxes are worth (the bound stays a valid lower bound), and "
            "the second, between two rungs on the same limits, what the search's "
            "parametrisation and its single gain solve cost (docs/search.md).")


def _road_note(data: ReportData) -> Paragraph:
    """What the road PSD shows, with the size of the aliasing at the top ISO band."""
    sp = data.road_spectrum
    n_top = 2.83  # the upper end of the ISO 8608 bands [cycle/m]
    i = int(np.argmin(np.abs(sp.n - n_top)))
    excess = sp.sampled[i] / sp.target[i] - 1
    return Paragraph((Text(
        f"Road PSD: the profile is sampled every {sp.spacing:.3g} m (speed times the "
        f"simulations' time step); the samples are exact in distribution, so their spectrum "
        f"is the scenario's folded about the Nyquist frequency {sp.nyquist:.3g} cycle/m "
        f"(red dotted), which the Welch estimate follows. The folding lifts it above Gd(n) "
        f"by {100 * excess:.1f} % at {n_top} cycle/m and by a factor pi^2/4 = 2.47 at the "
        f"Nyquist frequency. The shaded bands are the ISO 8608 classes (n0-form), each "
        f"letter between its class's lower and upper boundary; this road's Gd(n0) = "
        f"{data.scenario.road.gd_n0:.4g} m^3 lies in class "
        f"{data.scenario.road.roughness_class(ISO8608_CLASSES)}."),))


def _history_note(data: ReportData, name: str) -> Paragraph:
    """The caption of the time-history and the road-event figures: what is simulated and
    what the dashed lines are."""
    sat = _saturation(data)
    force = (f"{sat['f1']:g} N front, {sat['f2']:g} N rear" if sat else "the actuator limit")
    lines = (f"The red dashed lines are the actuators' saturation, +-max_force ({force}): "
             "the exerted force (plotted) is the command -K x clipped there, so a force "
             "pinned on the line is a saturated actuator.")
    if name == "time_histories.png":
        return Paragraph((Text(
            "Time histories: simulated with the car's nonlinearities (actuator saturation, "
            "tyre lift-off, end-stops where declared) on one road drawn from the report's "
            f"seed {data.seed}, the first 10 s after a {HISTORY_SETTLE:g} s start-up. " + lines +
            " The grey dash-dot lines are the Table 3 limits. A limit bounds x90, the "
            "level |y| stays below 90 % of the time, not |y| itself: a response that meets "
            "its limit still crosses the line about 10 % of the time."),))
    ev = data.events
    what = (f"{ev.event.label()} at {ev.speed:g} m/s, {ev.lead:g} s of flat road first"
            if ev is not None else "a road event")
    return Paragraph((Text(
        f"Road event: the car from rest over a {what}, the same nonlinearities. " + lines
        + " After a step the forces settle on the steady force the gain asks for: above "
          "max_force the actuator stays saturated (see the verification above)."),))


def robust_summary_table(view: RobustView) -> Table:
    """Each design of the robust view: its comfort at the nominal condition, its worst case
    (and where), the conditions exceeding a limit and its largest x90 / limit."""
    rows = [("design", "source", "comfort at nominal", "worst-case comfort",
             "worst-case handling", "worst-case force", "conditions exceeding a limit",
             "largest x90 / limit")]
    for d in view.designs:
        bad, total = d.failing
        top, i, j = d.largest_ratio
        rows.append((d.label, d.source, f"{d.nominal['comfort']:.4g}",
                     f"{d.worst['comfort']:.4g} ({d.worst_condition['comfort']})",
                     f"{d.worst['handling']:.4g} ({d.worst_condition['handling']})",
                     f"{d.worst['force']:.4g} ({d.worst_condition['force']})",
                     f"{bad} of {total}",
                     f"{top:.3g} ({TABLE3_VARIABLES[j]} on {view.conditions[i]})"
                     + (" FAIL" if top > 1 else "")))
    return Table(tuple(rows), left=(0, 1))


def robust_design_table(view: RobustView, design: RobustDesignView) -> Table:
    """x90 / limit of one design: a row per condition, a column per Table 3 variable (a cell
    above 1 ends in FAIL)."""
    rows = [("condition", *TABLE3_VARIABLES)]
    for name, r in zip(view.conditions, design.ratios, strict=True):
        rows.append((name, *[f"{v:.3f}" + (" FAIL" if v > 1 else "") for v in r]))
    return Table(tuple(rows), left=(0,))


def _robust_yardstick(data: ReportData, view: RobustView) -> tuple[Span, ...]:
    rb = view.bound
    n = len(rb.bounds)
    if rb.infeasible:
        names = ", ".join(b.condition for b in rb.infeasible)
        return (Text(f"On {names} no linear state feedback meets every limit (LMI "
                     "programme infeasible), so no design is feasible on every condition."),)
    if data.comfort == "wk":
        return (Text("No LMI bound exists for the Wk-weighted comfort measure here: the "
                     "per-condition bounds are computed on the raw accelerations only."),)
    top = rb.largest
    if top is None:
        return (Text("No per-condition LMI bound has been computed: run "),
                Code(f"halfcar-tune bound --scenario {data.scenario.name}"),
                Text(" (each condition's bound is then cached and shown here)."))
    best = data.best_feasible_comfort
    ratio = (f" The best worst-case comfort found here, {best:.5g}, is "
             f"{best / top.comfort:.3f} times it." if math.isfinite(best)
             else " No trial of this study is feasible on every condition.")
    values = "; ".join(f"{b.condition} {b.comfort:.4g}" for b in rb.bounds if b.feasible)
    ratio += "".join(f" {n[0].upper()}{n[1:]}." for n in view.direct_notes)
    direct = view.direct
    if direct is not None and direct.status == "feasible" and math.isfinite(best):
        ratio += (f" The ladder: largest bound {top.comfort:.5g} <= direct-gain optimum "
                  f"{direct.comfort:.5g} ({direct.comfort / top.comfort:.3f} x: one 2 x 12 gain "
                  "on the plant states optimised on every condition at once) <= best weight "
                  f"design {best:.5g} ({best / top.comfort:.3f} x).")
    return (Text(
        f"Each condition's LMI bound is the least comfort any linear feedback of that "
        f"condition's augmented state (road included) reaches under every other limit, so "
        f"the largest, {top.comfort:.5g} on {top.condition} ({rb.computed} of {n} conditions "
        f"computed), is a lower bound on the worst-case comfort of every design." + ratio
        + f" Per condition: {values}."),)


def _robust_blocks(data: ReportData, view: RobustView, figures: Sequence[Path]
                   ) -> list[Block]:
    nominal = view.conditions[0]
    lqg = not any(d.label == "nominal best" for d in view.designs)
    made = (f"Every design's sampled LQG controller is made on the nominal car at each "
            f"condition's speed (scheduled on the speed the car measures) and evaluated on "
            f"each of the {len(view.conditions)} conditions' own plant (masses, speed, "
            "rear-wheel delay, road)" if lqg else
            f"Every design is made once, on the nominal condition {nominal}, and evaluated on "
            f"each of the {len(view.conditions)} conditions' own plant (masses, speed, "
            "rear-wheel delay, road)")
    nominal_best = ("" if lqg else
                    " The nominal best is the design tuned for the nominal condition alone: "
                    "the first column below shows what robustness costs there, the last how "
                    "far the nominal design falls outside its limits elsewhere.")
    out: list[Block] = [
        Heading(2, (Text("Across the operating conditions"),)),
        Paragraph((Text(
            f"{made}. The tables above give the worst case over the conditions; here each "
            f"design is shown condition by condition.{nominal_best} The time histories, road "
            "spectrum and frequency responses further down are of the nominal condition."),)),
        robust_summary_table(view),
    ]
    out += [Image(p, FIGURES[p.name]) for p in figures if p.name == "conditions.png"]
    for d in view.designs:
        out.append(Heading(3, (Text(f"{d.label}: x90 / limit on every condition"),)))
        out.append(Paragraph((Text(f"{d.source}; "), Code(design_options(data.method,
                                                                          d.weights)))))
        out.append(robust_design_table(view, d))
    out.append(Heading(3, (Text("The robust yardstick"),)))
    out.append(Paragraph(_robust_yardstick(data, view)))
    return out


def verification_x90_table(v: Verification) -> Table:
    """Each Table 3 variable of one verified design: its limit, the linear x90, the simulated
    x90 +- its 95 % half-width and the ratio to the limit (pass, FAIL or undecided by the pass
    rule, :attr:`~halfcar_tune.study.verification.verify.Verification.judged`); for ``f1,
    f2`` the exerted (clipped) force and the command ``-K x`` before the clip, which the rule
    reads."""
    rows = [("variable", "unit", "limit", "linear x90", "simulated x90 +- CI",
             "simulated / limit")]
    for var in TABLE3_VARIABLES:
        lim = v.limits[var]
        keys = [var, f"{var}_cmd"] if var in ("f1", "f2") else [var]
        for key in keys:
            sim, ci = v.simulated_x90[key], v.ci[key]
            judged = key == f"{var}_cmd" or var not in ("f1", "f2")
            verdict = ({"pass": " pass", "fail": " FAIL"}.get(v.judged.get(var, ""),
                                                              " undecided")
                       if judged else "")
            name = (var if var not in ("f1", "f2")
                    else f"{var} commanded" if judged else f"{var} exerted")
            rows.append((name, UNITS[var], f"{lim:g}", f"{v.linear_x90[var]:.4g}",
                         f"{sim:.4g} +- {ci:.2g}", f"{sim / lim:.3f}{verdict}"))
    return Table(tuple(rows), left=(0, 1))


def _widest_ci(view: VerificationView) -> str:
    """The widest half-width the section shows, relative to its simulated x90."""
    rel = [v.ci[k] / v.simulated_x90[k] for v in view.results.values() for k in
           (f"{var}_cmd" if var in ("f1", "f2") else var for var in TABLE3_VARIABLES)
           if v.simulated_x90[k] > 0]
    return (f"here at most {100 * max(rel):.2g} % of the simulated x90" if rel
            else "no design simulated")


def verification_hardware_table(v: Verification) -> Table:
    """How often each nonlinearity acted on the random road: each actuator's saturated
    fraction, each tyre's lift-off fraction and each end-stop's hits."""
    rows = [("nonlinearity", "front", "rear"),
            ("actuator saturated [% of time]",
             *[f"{100 * v.saturated_fraction[k]:.3g}" for k in ("f1", "f2")]),
            ("tyre lifted off [% of time]",
             *[f"{100 * v.lift_off_fraction[k]:.3g}" for k in ("tyre1", "tyre2")]),
            ("end-stop hits [-]", *[str(v.stop_hits[k]) for k in ("stop1", "stop2")])]
    return Table(tuple(rows), left=(0,))


def verification_events_table(v: Verification) -> Table:
    """Each road event of one verified design: the peaks of the seat accelerations and of
    the exerted forces, the settling time, the steady commanded forces and whether a limit
    cycle remains."""
    rows: list[tuple[str, ...]] = [
            ("event", "speed [m/s]", "peak xp1_acc [m/s^2]", "peak xp2_acc [m/s^2]",
             "peak f1 [N]", "peak f2 [N]", "settling time [s]", "steady f1 [N]",
             "steady f2 [N]", "limit cycle")]
    for e in v.events:
        settle = "not settled" if e.settling_time is None else f"{e.settling_time:.3g}"
        rows.append((e.event.label(), f"{e.speed:g}",
                     *[f"{e.peaks[k]:.4g}" for k in ("xp1_acc", "xp2_acc", "f1", "f2")],
                     settle, *[f"{f:.1f}" for f in e.steady_force],
                     "yes FAIL" if e.limit_cycle else "no"))
    return Table(tuple(rows), left=(0, 9))


def _verification_blocks(data: ReportData) -> list[Block]:
    from halfcar_tune.output.report_robust_loop import robustness_blocks

    view = data.verification
    if view is None:
        return []
    fmax = next(iter(view.results.values())).max_force if view.results else None
    out: list[Block] = [
        Heading(2, (Text("Verification on the car with its nonlinearities"),)),
        Paragraph((Text(
            "The tables above are the linear model's. Here Table 5 ADM and the four Pareto "
            "designs are simulated in time domain"
            + (" (each the sampled LQG controller, run as on the car: its sensors with their "
               "noise, its rate, delay and held command; the road events without the noise)"
               if data.sensors is not None else "")
            + " with what the linear model leaves out: "
            "the actuator force clipped at its maximum"
            + (f" ({fmax[0]:g} N front, {fmax[1]:g} N rear)" if fmax else "")
            + ", with its lag where the scenario declares one; tyres that push only (a "
            "wheel lifts off when its load would go negative); and the end-stops where "
            f"declared. Each design meets the same {view.realisations} seeded realisations "
            f"of the random road, {view.duration:g} s each after the start-up (seed "
            f"{view.seed}), then each default road event on an otherwise flat road. "
            "Simulated x90 is the 90 % quantile of |y| averaged over the realisations, +- "
            "its Student-t 95 % half-width (" + _widest_ci(view) + "; "),
            Code("halfcar-tune verify"), Text(
            " runs the full-length check). A design passes when every Table 3 x90 is below "
            "its limit with 95 % confidence, simulated + CI <= limit (for the forces, the "
            "command -K x before the clip: above the limit exactly when the actuator "
            "saturates more than 10 % of the time); where the loop stayed linear on every "
            "road (no lag, saturation, lift-off or stop contact) on the exact linear x90 "
            "instead; a limit inside the CI is undecided, not a pass; and "
            "after every event the forces come to rest (no limit cycle, no steady force "
            "above the maximum). Settling time: from the rear wheel leaving the event until "
            f"the seat accelerations and forces stay within {100 * SETTLING_BAND:g} % of "
            f"their peaks around their final values; steady force: the mean command over "
            f"the last {FINAL_WINDOW:g} s."),)),
    ]
    for name, v in view.results.items():
        out.append(Heading(3, (Text(f"{name}: " + ("passes" if v.passes else "FAILS")),)))
        out.append(verification_x90_table(v))
        out.append(verification_hardware_table(v))
        out.append(verification_events_table(v))
        out += robustness_blocks(v)
        if v.passes:
            events = v.event_verdict()
            out.append(Paragraph((Text(f"{name} passes: every limit holds in simulation"
                                       + (f"; {events}." if events else ".")),)))
        else:
            out.append(Paragraph((Text(f"{name} fails:"),)))
            out.append(BulletList(tuple((Text(r),) for r in
                                        (*v.reasons, *([v.event_verdict()] if v.unsettled
                                                        else [])))))
    for name, why in view.errors.items():
        out.append(Heading(3, (Text(f"{name}: not simulated"),)))
        out.append(Paragraph((Text(why),)))
    return out


def report_blocks(data: ReportData, figures: Sequence[Path]) -> list[Block]:
    """The document: its blocks in order, the images those of ``figures``."""
    c = data.counts
    designs = data.designs
    with_weights = [d for d in designs if d.weights is not None]
    images: list[Block] = []
    for p in figures:
        if p.name == "conditions.png":
            continue  # shown with the conditions' tables
        images.append(Image(p, FIGURES[p.name]))
        if p.name == "road_psd.png":
            images.append(_road_note(data))
        elif p.name in ("time_histories.png", "event.png"):
            images.append(_history_note(data, p.name))
    return [
        Heading(1, (Text("Study "), Code(data.study_name))),
        Paragraph((Text(
            f"Method {data.method.upper()}, mode {data.mode}, comfort measure {data.comfort}; "
            f"{c.complete} complete trials ({c.feasible} feasible; {c.refined} of them local "
            f"refinements), {c.failed} failed; {c.evaluations} design evaluations in all; "
            f"Pareto front {c.pareto} designs" + (
                f", hypervolume {data.hypervolume[-1]:.4f} (reference point (1, 1, 1): "
                "every objective at its limit)." if data.hypervolume is not None
                and len(data.hypervolume) else ".")),)),
        Heading(2, (Text("Scenario"),)),
        BulletList(_scenario_items(data)),
        Heading(2, (Text("90 % bounds of the paper's designs and four Pareto designs"),)),
        Paragraph((Text(
            ("" if data.robust is None else
             f"On this scenario every value is the worst case over its "
             f"{len(data.robust.conditions)} operating conditions (see below). ") +
            "Each cell: x90 (ratio to its limit) pass/FAIL, on every row with a limit in "
            "force: Table 3, and the scenario's travel, tyre and buildability limits (a "
            "force's limit is the tighter of its Table 3 limit and its saturation cap; "
            "min a least value, ± a bound on the magnitude). Objectives: comfort = "
            "passenger-acceleration x90 / limit, handling = tyre-deflection x90 / static "
            "deflection, force = force x90 / limit (all minimised). Then the gain: "
            "min_damping the least damping ratio of the closed-loop modes; gain_position "
            "and gain_rate the largest |K| entry over the displacement and the rate states "
            "(N/rad, N s/rad if the pitch entry is the largest); step_force_f1, f2 the "
            f"steady forces after a {_step_height(data):g} m road step under both wheels; "
            "noise_force_f1, f2 the force s.d. from sensor noise on every state. The "
            "variables are explained below the gains."),)),
        x90_table(designs, limits_in_force(data.scenario)),
        Heading(2, (Text("Weights of the designs"),)),
        Paragraph((Text("The ten Table 5 weights (dimensionless; Bryson's rule divides each "
                        "by the square of its limit). Passive has none."),)),
        weights_table(designs),
        Paragraph((Text("Each design again, in full precision, as the options of "),
                   Code("halfcar-tune evaluate"), Text(" (or "), Code("crosscheck"),
                   Text(") that rebuild it on this scenario:"))),
        BulletList(tuple((Text(f"{d.name}: "),
                          Code(design_options(d.method, d.weights, d.trial)))
                         for d in with_weights)),
        *([Paragraph((Text("A design whose options name a weights file is a gain of the "
                           "search's gain refinement: its weights are the matched weighting "
                           "Q = K'RK, N = K'R of its gain (docs/search.md), written in that "
                           "file beside trials.csv."),))]
          if any(isinstance(d.weights, GainSpec) for d in designs) else []),
        Heading(2, (Text("Gains"),)),
        Paragraph((Text("The state feedback u = -K x of each design: a row per actuator "
                        "force (f1 front, f2 rear), a column per state. Full precision in "),
                   Code("gains.csv"), Text(" (units in "), Code("gains.units.csv"),
                   Text(")."))),
        gains_table(designs),
        Heading(2, (Text("Variables"),)),
        Table((("variable", "unit", "meaning"), *variable_legend(),
               *[(k, "-", v) for k, v in OBJECTIVE_DESCRIPTIONS.items()
                 if k in OBJECTIVES or data.mode == "penalty"]), left=(0, 1, 2)),
        *(_robust_blocks(data, data.robust, figures) if data.robust is not None else [
            Heading(2, (Text("The LMI yardstick"),)), Paragraph(_yardstick(data))]),
        *(sensor_blocks(data.sensors) if data.sensors is not None else []),
        *_verification_blocks(data),
        Heading(2, (Text("Plots"),)),
        *images,
        Paragraph((Text("Files: "), Code("trials.csv"), Text(" (every trial), "),
                   Code("pareto.csv"), Text(" (the feasible Pareto front), "),
                   Code("gains.csv"), Text(" (the gains above); each with its units in "),
                   Code("NAME.units.csv"), Text(" (column, unit, description)."))),
    ]


def report_numbers(md: str) -> list[str]:
    """Every numeric token in a report (for the tests)."""
    return re.findall(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", md)
