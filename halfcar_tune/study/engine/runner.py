"""The main job as a recipe: the weight search with the LMI bound computed beside it, then
the yardstick the run's best comfort is measured against, and the exit status.

:func:`run_search` starts the bound computation (a separate process, raw comfort only) and
runs :func:`~halfcar_tune.study.engine.search.search`, killing the bound process if the
search fails. :func:`measure_run` waits for that process (at most
:data:`~halfcar_tune.study.yardsticks.yardstick.BOUND_WAIT` seconds, each line of its
progress given to ``say``), builds the yardstick lines and the closing tally, and picks the
exit status (:data:`INTERRUPTED_STATUS` when the search was stopped before the study was
full). Writing the CSV files and the report, and the ladder's text, stay with the output
layer: the command line calls them between these two steps.
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from halfcar_tune.errors import HalfcarError

if TYPE_CHECKING:
    import optuna
    import pandas as pd

    from halfcar_tune.compute.evaluate import Plant
    from halfcar_tune.model.scenario import Scenario
    from halfcar_tune.study.engine.search import Progress, TuneResult
    from halfcar_tune.study.problem.config import SearchConfig
    from halfcar_tune.study.store.storage import StorageSpec
    from halfcar_tune.study.yardsticks.direct import DirectGain
    from halfcar_tune.study.yardsticks.sensor_bounds import SensorBounds

__all__ = ["INTERRUPTED_STATUS", "TIMEOUT_STATUS", "Ladder", "RunOutcome", "SearchRun",
           "measure_run", "nearest_miss", "robust_yardstick_lines", "run_search", "wait_for_bound"]

TIMEOUT_STATUS = 3
"""Exit status of a ``run`` that ``--timeout`` stopped before the study held ``--trials``
complete trials (0 means it holds them; 130 a signal stopped it; 2 an error)."""
INTERRUPTED_STATUS = 130
"""Exit status of a run stopped by SIGINT or SIGTERM before its study was full (128 +
SIGINT, what a shell reports): the study is saved and a rerun continues it."""


@dataclass(frozen=True)
class SearchRun:
    """A finished search and the bound computation started beside it."""

    config: SearchConfig
    result: TuneResult
    bound_process: Any = None
    """The :class:`subprocess.Popen` computing the LMI bound(s) into the cache, or None
    (Wk comfort, or every bound already cached)."""


@dataclass(frozen=True)
class Ladder:
    """What :func:`~halfcar_tune.output.ladder.ladder_lines` places the best design
    against: its comfort, the LMI bound and the direct-gain optimum."""

    best: float
    bound: float | None
    direct: DirectGain | None
    comfort: str
    sensors: SensorBounds | None = None
    """With the LQG controller (raw comfort): the sampled state-feedback and output-feedback
    bounds, the rungs between the LMI bound and the best design."""
    same_weights_state: float = float("nan")
    """With the LQG controller: the comfort of the best LQG design's weights as the
    continuous state-feedback design (every state measured) [-]."""
    table3_bound: float | None = None
    """When :attr:`bound` is the bound with the scenario's x90 caps: the Table 3 bound
    alone [-] (the ladder's labelled second line)."""


@dataclass(frozen=True)
class RunOutcome:
    """What a run measured and how it ends, ready to print in this order: the
    :attr:`yardstick` lines, the :attr:`ladder`'s lines, the :attr:`tally`, (the files
    written,) the :attr:`closing` lines; then exit with :attr:`status`."""

    yardstick: tuple[str, ...]
    ladder: Ladder | None
    tally: tuple[str, ...]
    closing: tuple[str, ...]
    interrupted: bool
    """The search stopped before the study was full: no report is written."""
    status: int
    """0 (the study holds the trials asked), :data:`TIMEOUT_STATUS` or
    :data:`INTERRUPTED_STATUS`."""


def run_search(config: SearchConfig, *, opened: tuple[optuna.Study, StorageSpec],
               progress: Callable[[Progress], None] | None = None) -> SearchRun:
    """Start the LMI bound computation (raw comfort only) and run the search on ``opened``.

    Raises
    ------
    HalfcarError
        As :func:`~halfcar_tune.study.engine.search.search`; the bound process is killed
        first.
    """
    from halfcar_tune.study.engine.search import search
    from halfcar_tune.study.yardsticks.yardstick import start_bound, start_robust_bound

    scenario = config.scenario
    start = start_robust_bound if scenario.conditions is not None else start_bound
    bound_proc = start(scenario) if config.comfort == "raw" else None
    try:
        result = search(config, opened=opened, progress=progress)
    except HalfcarError:
        if bound_proc is not None:
            bound_proc.kill()
        raise
    return SearchRun(config, result, bound_proc)


def wait_for_bound(plant: Plant, proc: Any, *, say: Callable[[str], None]) -> None:
    """Wait for the bound computation ``proc`` of ``plant`` (at most 300 s, then kill it).

    On a scenario with conditions one line per bound as it lands
    (:func:`~halfcar_tune.study.yardsticks.yardstick.wait_for_robust_bounds`); otherwise
    one line if it is still running."""
    from halfcar_tune.study.yardsticks.yardstick import BOUND_WAIT, wait_for_robust_bounds

    if plant.scenario.conditions is not None:
        wait_for_robust_bounds(plant, proc, say=say)
        return
    if proc.poll() is None:
        say(f"waiting for the LMI bound computation (at most {BOUND_WAIT:g} s)")
    try:
        proc.wait(timeout=BOUND_WAIT)
    except subprocess.TimeoutExpired:
        proc.kill()


def measure_run(run: SearchRun, plant: Plant, trials: pd.DataFrame, *,
            say: Callable[[str], None]) -> RunOutcome:
    """The yardstick of a finished run, its tally and its exit status.

    Parameters
    ----------
    run
        From :func:`run_search`; its bound process is waited for here.
    plant
        The prepared scenario of the run.
    trials
        The study's trials frame (:func:`~halfcar_tune.study.tables.results.trials_frame`).
    say
        Where the lines of the wait for the bound go (one at a time, as they happen).
    """
    config = run.config
    if run.bound_process is not None:
        wait_for_bound(plant, run.bound_process, say=say)
    feas = trials[trials["feasible"]]
    best = float(feas["comfort"].min()) if not feas.empty else math.nan
    yardstick: list[str] = []
    ladder = None
    if plant.scenario.conditions is not None:  # the nominal bound and direct gain do not apply
        if config.comfort == "raw":
            yardstick += robust_yardstick_lines(plant, feas, trials, method=config.method,
                                                comfort=config.comfort)
    else:
        from halfcar_tune.study.yardsticks.yardstick import (
            checked_bound,
            direct_after_run,
            scenario_caps,
        )

        proc = run.bound_process  # started because the cache had no bound that passed
        ours = proc is not None and proc.poll() == 0
        checked = (checked_bound(plant, best, solved_by_this_run=ours)
                   if config.comfort == "raw" else None)
        bound = checked.result if checked is not None else None
        yardstick += checked.notes if checked is not None else ()
        if bound is not None and not bound.feasible:
            yardstick.append("LMI bound: no linear state feedback meets every limit of this "
                             "scenario")
        elif not feas.empty and config.controller_kind == "lqg":
            ladder = _lqg_ladder(plant, feas, best, bound.comfort if bound is not None else None,
                                 config.method, config.comfort)
        elif not feas.empty:
            bound_value = bound.comfort if bound is not None else None
            table3 = None
            if bound is not None and scenario_caps(plant.scenario):
                capped = checked_bound(plant, best, solved_by_this_run=ours, caps=True)
                yardstick += capped.notes
                if capped.result is not None and capped.result.feasible:
                    table3, bound_value = bound_value, capped.result.comfort
            direct = direct_after_run(plant, trials, method=config.method,
                                      comfort=config.comfort, bound=bound_value or math.nan)
            yardstick += direct.notes
            ladder = Ladder(best, bound_value, direct.result, config.comfort,
                            table3_bound=table3)
    n_complete = int((trials["state"] == "COMPLETE").sum())
    n_feasible = int(trials["feasible"].sum())
    n_fail = int((trials["state"] == "FAIL").sum())
    tally = []
    b = plant.scenario.buildable
    if b.any and b.noise_force is None:
        why = ("the sampled loop's force x90 and saturation cap hold the sensors' real noise, "
               "so the state-feedback noise model is left out; its designs are not held to "
               "the noise_force limit a scenario such as paper sets, one reason they can beat "
               "paper's full-state designs" if config.controller_kind == "lqg"
               else "the force from sensor noise through the gain is not limited")
        tally.append(f"(no noise_force cap on {plant.scenario.name}, whose other buildability "
                     f"limits hold: {why}; docs/buildable.md)")
    if ladder is not None and ladder.sensors is not None and plant.scenario.buildable.any:
        tally.append("(the LMI bound holds the Table 3 limits only; the sampled bounds hold "
                     "them and the buildability caps (travel, tyre, saturation), not the "
                     "structural limits (damping, step force): all stay valid lower bounds; "
                     "docs/sensors.md)")
    elif ladder is not None and plant.scenario.buildable.any:
        from halfcar_tune.study.yardsticks.yardstick import scenario_caps as caps_of

        caps_held = ladder.table3_bound is not None or not caps_of(plant.scenario)
        tally.append(f"({ladder_limits_note(plant.scenario, caps_held)}: the bound stays a "
                     "valid lower bound; the last gap is between two rungs on the same "
                     "limits; docs/search.md)")
    tally.append(robustness_line(plant))
    from halfcar_tune.study.engine.gain_refine import QUICK_GAIN_ENV, quick_gain

    if config.gain_refine and config.controller_kind == "state" and quick_gain():
        tally.append(f"quick gain refinement: {QUICK_GAIN_ENV} is set (one gain task, one "
                     "round, no random starts: the search stops short of its best; "
                     "docs/search.md)")
    q = run.result.quality
    if q is not None and q.hypervolume is not None:
        tally.append(f"hypervolume of the feasible front {q.hypervolume:.4f} (reference point: "
                     "every objective at its limit, (1, 1, 1))")
    effort = (f"; {q.refined} refined, {q.evaluations} design evaluations in all"
              if q is not None else "")
    v = run.result.verification
    if v is None and run.result.unverified:
        tally.append(f"not verified in time domain: {run.result.unverified}; the front, the "
                     "best designs above and pareto.csv are feasible in the linear model only "
                     "(docs/verification.md)")
    if v is not None:
        what = (" as they run on the car (sensors and their noise, rate, delay)"
                if config.controller_kind == "lqg" else "")
        tally.append(f"verified in time domain{what} (saturation, tyre lift-off, end-stops, "
                     f"road events): {v.verified} front designs this run, {v.passed} pass; the "
                     f"front of the designs that pass has {v.front} (a design that fails is not "
                     "feasible; trials.csv says why)")
    tally.append(f"{n_complete} complete ({n_feasible} feasible{effort}), {n_fail} failed")
    r = run.result
    held = f"the study holds {r.complete} of the {config.trials} complete trials asked"
    if r.interrupted:
        closing = f"interrupted: {held}; it is saved; rerun the same command to continue"
        status = INTERRUPTED_STATUS
    elif r.timed_out:
        closing = (f"timed out: --timeout {config.timeout:g} s reached and {held}; rerun the "
                   "same command to continue")
        status = TIMEOUT_STATUS
    else:
        closing, status = f"done: {held}", 0
    return RunOutcome(tuple(yardstick), ladder, tuple(tally), (closing,), r.interrupted,
                      status)


def _lqg_ladder(plant: Plant, feas: pd.DataFrame, best: float, bound: float | None,
                method: str, comfort: str) -> Ladder:
    """The ladder of an LQG run: the sensor bounds (raw comfort) and the best design's
    weights measured as continuous state feedback."""
    from halfcar_tune.errors import DesignError, EvaluationError
    from halfcar_tune.study.problem.design_spec import as_state_feedback
    from halfcar_tune.study.problem.objectives import measure
    from halfcar_tune.study.tables.results import row_design
    from halfcar_tune.study.yardsticks.sensor_bounds import sensor_bounds

    sb = sensor_bounds(plant) if comfort == "raw" else None
    row = feas.loc[feas["comfort"].idxmin()]
    try:
        same = measure(plant, method, as_state_feedback(row_design(row)), comfort=comfort,
                       controller="state").comfort
    except (DesignError, EvaluationError):
        same = math.nan
    return Ladder(best, bound, None, comfort, sensors=sb, same_weights_state=same)


def ladder_limits_note(scenario: Scenario, with_caps: bool = True) -> str:
    """Which limits each rung of the state-feedback ladder holds on ``scenario``: the LMI
    bound Table 3's and the x90 caps, the search's limits that are convex in its programme
    (it relaxes the others); the direct-gain optimum and the best design of the search every
    limit of the search."""
    from halfcar_tune.study.yardsticks.yardstick import bound_holds

    bound = bound_holds(scenario)
    if not with_caps:
        bound = "the Table 3 limits only (its x90-caps version was not available)"
    return (f"the LMI bound holds {bound}; the direct-gain optimum and the best design of the "
            "search hold every limit of the search")


def robustness_line(plant: Plant) -> str:
    """What the run held of the recommended robustness limits, and what its scenario relaxes
    (:func:`~halfcar_tune.model.robustness.relaxed_limits`)."""
    from halfcar_tune.model.robustness import RECOMMENDED, relaxed_limits

    r = plant.scenario.robustness
    units = r.units()
    relaxed = relaxed_limits(r)

    def show(limits: object, names: tuple[str, ...]) -> str:
        return ", ".join(f"{n} {getattr(limits, n):g}"
                         + ("" if units[n] == "-" else f" {units[n]}") for n in names)

    held = tuple(n for n in r.as_dict() if getattr(r, n) is not None)
    text = (f"robustness limits held: {show(r, held)}" if held
            else "robustness limits held: none")
    if relaxed:
        text += (f"; relaxed from the recommended ({show(RECOMMENDED, relaxed)}) by "
                 f"{plant.scenario.name}")
    return text + " (docs/robust-loop.md)"


def nearest_miss(plant: Plant, trials: Any) -> str:
    """Where the design nearest to feasible (the least largest x90 / limit over every
    condition and variable) fails, from the per-condition columns of the trials."""
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    conds = plant.scenario.conditions
    done = trials[trials["state"] == "COMPLETE"]
    if conds is None or done.empty:
        return ""
    lim = plant.scenario.limits.as_dict()
    cols = [(c, v) for c in conds.names for v in TABLE3_VARIABLES]
    ratios = done[[f"{c}:x90_{v}" for c, v in cols]].to_numpy(dtype=float) / [
        lim[v] for _, v in cols]
    worst = ratios.max(axis=1)
    i = int(worst.argmin())
    c, v = cols[int(ratios[i].argmax())]
    return (f"; the nearest design, trial {int(done.iloc[i]['number'])}, exceeds "
            f"{c}:{v} by {100 * (worst[i] - 1):.3g} %")


def robust_yardstick_lines(plant: Plant, feasible: Any, trials: Any = None, *,
                           method: str = "adm", comfort: str = "raw") -> list[str]:
    """The robust run's yardstick: the best worst-case comfort against the largest cached
    per-condition LMI bound, or the conditions on which no linear feedback is feasible; the
    cached robust direct-gain optimum only once checked (its notes say how)."""
    from halfcar_tune.study.yardsticks.yardstick import cached_robust_bound

    rb = cached_robust_bound(plant)
    n = len(rb.bounds)
    if rb.infeasible:
        return [f"LMI bound: on condition {b.condition} no linear state feedback meets every "
                f"limit (relaxing one of {', '.join(b.relax) or 'no single limit'} alone would "
                "change that), so no design is feasible on every condition"
                for b in rb.infeasible]
    top = rb.largest
    if top is None:
        return [f"robust yardstick: no per-condition LMI bound computed yet (run halfcar-tune "
                f"bound --scenario {plant.scenario.name})"]
    if rb.computed < n:  # a partial set: its largest is no yardstick, so no ratio or ladder
        return [f"yardstick incomplete: {rb.computed} of {n} bounds computed; run "
                f"`halfcar-tune bound --scenario {plant.scenario.name}` to finish"]
    if feasible.empty:
        miss = nearest_miss(plant, trials) if trials is not None else ""
        return [f"robust yardstick: largest per-condition LMI bound {top.comfort:.5g} "
                f"({top.condition}; {rb.computed} of {n} conditions computed): every condition "
                "alone admits a feasible linear feedback, but no design found is feasible on "
                f"every condition{miss}"]
    best = float(feasible["comfort"].min())
    lines = [f"best worst-case comfort {best:.5g} is {best / top.comfort:.3f} x the largest "
             f"per-condition LMI bound {top.comfort:.5g} ({top.condition}; {rb.computed} of "
             f"{n} conditions computed; a lower bound on the worst case of any linear feedback)"]
    from halfcar_tune.study.yardsticks.yardstick import robust_direct_after_run

    checked = robust_direct_after_run(plant, trials if trials is not None else feasible,
                                      method=method, comfort=comfort, bound=top.comfort)
    lines += checked.notes
    direct = checked.result
    if direct is not None and direct.status == "feasible":
        lines.append(f"the ladder: largest per-condition LMI bound {top.comfort:.5g} (1) <= "
                     f"direct-gain optimum on every condition {direct.comfort:.5g} "
                     f"({direct.comfort / top.comfort:.3f} x) <= best design of the search "
                     f"{best:.5g} ({best / top.comfort:.3f} x)")
    else:
        lines.append(f"(for the middle rung: halfcar-tune direct --from-study <this study>, "
                     f"about 20 s a start on {n} conditions)")
    return lines
