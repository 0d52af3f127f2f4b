"""The run's recipe (study.engine.runner): the wait for the nominal bound process, the
yardstick and tally lines, and the exit status, with fake processes and trials."""

from __future__ import annotations

import subprocess
from dataclasses import dataclass

import pandas as pd
import pytest

from halfcar_tune.compute.evaluate import Plant, prepare
from halfcar_tune.study.engine.runner import (
    INTERRUPTED_STATUS,
    TIMEOUT_STATUS,
    SearchRun,
    measure_run,
    wait_for_bound,
)


@pytest.fixture(scope="module")
def plant() -> Plant:
    return prepare("paper")


class SlowProcess:
    """A bound process still running after the wait: it is killed."""

    def __init__(self) -> None:
        self.killed = False

    def poll(self) -> int | None:
        return None

    def wait(self, timeout: float | None = None) -> int:
        raise subprocess.TimeoutExpired("bound", timeout or 0)

    def kill(self) -> None:
        self.killed = True


@dataclass(frozen=True)
class FakeResult:
    interrupted: bool
    timed_out: bool = False
    complete: int = 2
    quality: None = None
    verification: None = None
    unverified: str | None = None


@dataclass(frozen=True)
class FakeConfig:
    comfort: str = "wk"
    method: str = "adm"
    trials: int = 3
    timeout: float | None = 5.0
    verify: bool = True
    controller_kind: str = "state"
    gain_refine: bool = False


ROBUSTNESS = ("robustness limits held: min_disk_margin 0.67, max_time_constant 4 s, "
              "max_saturated_time_constant 10 s; relaxed from the recommended "
              "(load_travel_ratio 1, load_force 450 N, offset_force 100 N) by paper "
              "(docs/robust-loop.md)")
"""The tally's robustness line of a paper run (issue 28 item 2)."""


def _trials() -> pd.DataFrame:
    return pd.DataFrame({"state": ["COMPLETE", "COMPLETE", "FAIL"],
                         "feasible": [False, False, False], "comfort": [0.1, 0.2, None]})


def test_a_bound_process_past_its_wait_is_said_and_killed(plant: Plant) -> None:
    lines: list[str] = []
    proc = SlowProcess()
    wait_for_bound(plant, proc, say=lines.append)
    assert lines == ["waiting for the LMI bound computation (at most 300 s)"]
    assert proc.killed


@pytest.mark.parametrize(("interrupted", "timed_out", "status", "closing"), [
    (False, False, 0, "done: the study holds 2 of the 3 complete trials asked"),
    (False, True, TIMEOUT_STATUS, "timed out: --timeout 5 s reached and the study holds 2 of "
                                  "the 3 complete trials asked; rerun the same command to "
                                  "continue"),
    (True, False, INTERRUPTED_STATUS, "interrupted: the study holds 2 of the 3 complete "
                                      "trials asked; it is saved; rerun the same command to "
                                      "continue"),
])
def test_the_outcome_tallies_and_picks_the_status(plant: Plant, interrupted: bool,
                                                  timed_out: bool, status: int,
                                                  closing: str) -> None:
    run = SearchRun(FakeConfig(), FakeResult(interrupted, timed_out))  # type: ignore[arg-type]
    outcome = measure_run(run, plant, _trials(), say=print)
    assert outcome.yardstick == () and outcome.ladder is None
    assert outcome.tally == (ROBUSTNESS, "2 complete (0 feasible), 1 failed")
    assert outcome.status == status and outcome.interrupted is interrupted
    assert outcome.closing == (closing,)


def test_a_front_not_verified_is_said(plant: Plant) -> None:
    """A search that skipped the time-domain check (``HALFCAR_NO_VERIFY``, ``--no-verify``)
    says so in the tally, never as a verified front."""
    result = FakeResult(False, unverified="HALFCAR_NO_VERIFY is set")
    outcome = measure_run(SearchRun(FakeConfig(), result),  # type: ignore[arg-type]
                          plant, _trials(), say=print)
    assert outcome.tally == (
        ROBUSTNESS,
        "not verified in time domain: HALFCAR_NO_VERIFY is set; the front, the best designs "
        "above and pareto.csv are feasible in the linear model only (docs/verification.md)",
        "2 complete (0 feasible), 1 failed")


def test_a_quick_gain_refinement_is_said(plant: Plant, monkeypatch: pytest.MonkeyPatch
                                         ) -> None:
    """A state feedback's run with ``HALFCAR_QUICK_GAIN`` set (one gain task, one round, no
    random starts) says so; without it, or without the gain refinement, nothing."""
    result = FakeResult(False, unverified="HALFCAR_NO_VERIFY is set")
    quick = ("quick gain refinement: HALFCAR_QUICK_GAIN is set (one gain task, one round, no "
             "random starts: the search stops short of its best; docs/search.md)")
    monkeypatch.setenv("HALFCAR_QUICK_GAIN", "1")
    tally = measure_run(SearchRun(FakeConfig(gain_refine=True), result),  # type: ignore[arg-type]
                        plant, _trials(), say=print).tally
    assert tally[:2] == (ROBUSTNESS, quick)
    for config in (FakeConfig(gain_refine=False),
                   FakeConfig(gain_refine=True, controller_kind="lqg")):
        tally = measure_run(SearchRun(config, result),  # type: ignore[arg-type]
                            plant, _trials(), say=print).tally
        assert quick not in tally
    monkeypatch.delenv("HALFCAR_QUICK_GAIN")
    tally = measure_run(SearchRun(FakeConfig(gain_refine=True), result),  # type: ignore[arg-type]
                        plant, _trials(), say=print).tally
    assert quick not in tally and len(tally) == 3


def test_the_ladder_note_says_what_the_direct_rung_holds() -> None:
    """Issue 29: "the LMI bound and the direct-gain optimum hold the Table 3 limits only" was
    false for the direct rung; now the rungs that certify the search hold its limits: the
    bound those convex in its programme (and it names the ones it relaxes), the direct rung
    every one."""
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.engine.runner import ladder_limits_note

    note = ladder_limits_note(prepare("paper").scenario)
    assert "the LMI bound holds the Table 3 limits and the x90 caps (travel1, travel2, " \
           "tyre1, tyre2, saturation)" in note
    assert "it relaxes min_damping, step_height, noise_force, [robustness]" in note
    assert "the direct-gain optimum and the best design of the search hold every limit of " \
           "the search" in note
    assert "hold the Table 3 limits only" not in note
    fallback = ladder_limits_note(prepare("paper").scenario, with_caps=False)
    assert "the Table 3 limits only (its x90-caps version was not available)" in fallback
