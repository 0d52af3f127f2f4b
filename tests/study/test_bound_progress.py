"""The first run of a robust scenario says, on stderr, each per-condition bound as it lands
while it waits for the second process (issue 17, item 15): tested with a fake process, a
fake cache and a fake clock, so nothing depends on the machine's load."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from halfcar_tune.compute.evaluate import Plant, prepare
from halfcar_tune.study.yardsticks import yardstick
from halfcar_tune.study.yardsticks.yardstick import ConditionBound, RobustBound


@pytest.fixture(scope="module")
def robust_plant() -> Plant:
    return prepare("paper-robust")


class FakeProcess:
    """A bound process that runs for ``polls`` polls, then exits with ``status``."""

    def __init__(self, polls: int, status: int = 0) -> None:
        self.polls, self.status, self.killed = polls, status, False

    def poll(self) -> int | None:
        if self.killed:
            return -9
        self.polls -= 1
        return None if self.polls >= 0 else self.status

    def kill(self) -> None:
        self.killed = True

    def wait(self, timeout: float | None = None) -> int:
        return -9 if self.killed else self.status


def _bounds(names: tuple[str, ...], done: dict[str, float | None]) -> RobustBound:
    return RobustBound(tuple(
        ConditionBound(n, "not computed", None, math.nan, {}) if n not in done else
        ConditionBound(n, "infeasible", False, math.nan, {}) if done[n] is None else
        ConditionBound(n, "optimal", True, float(done[n]), {})  # type: ignore[arg-type]
        for n in names))


def _fake_cache(monkeypatch: pytest.MonkeyPatch, names: tuple[str, ...],
                landings: list[dict[str, float | None]]) -> None:
    """Each read of the cache shows the next state of ``landings`` (the last one stays)."""
    states = iter(landings)
    current = [landings[0]]

    def read(plant: Plant, path: Path | None = None) -> RobustBound:
        current[0] = next(states, current[0])
        return _bounds(names, current[0])

    monkeypatch.setattr(yardstick, "cached_robust_bound", read)
    stamp = iter(range(10**6))
    monkeypatch.setattr(yardstick, "_mtime", lambda path: next(stamp))


def test_one_line_per_bound_as_it_lands(robust_plant: Plant,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    names = yardstick._robust_plants(robust_plant)[0]
    a, b, c = names[:3]
    rest = {n: 0.05 for n in names[3:]}
    _fake_cache(monkeypatch, names, [
        {a: 0.0328},  # computed during the search
        {a: 0.0328},
        {a: 0.0328, b: 0.0412},
        {a: 0.0328, b: 0.0412, c: None},
        {a: 0.0328, b: 0.0412, c: None, **rest},
    ])
    clock = iter(float(t) for t in range(1000))
    lines: list[str] = []
    rb = yardstick.wait_for_robust_bounds(robust_plant, FakeProcess(6), say=lines.append,
                                          clock=lambda: next(clock), sleep=lambda s: None)
    assert rb.computed == 12
    assert lines[0] == ("waiting for the per-condition LMI bounds: 1 of 12 computed during "
                        "the search (at most 300 s more)")
    assert lines[1].startswith(f"bound 2 of 12: {b} 0.0412 (") and lines[1].endswith(" s)")
    assert lines[2].startswith(f"bound 3 of 12: {c} infeasible (")
    assert [ln.split(":")[0] for ln in lines[3:]] == [f"bound {k} of 12" for k in range(4, 13)]
    assert len(lines) == 12


def test_a_stalled_computation_says_so_and_is_stopped(robust_plant: Plant,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    names = yardstick._robust_plants(robust_plant)[0]
    _fake_cache(monkeypatch, names, [{names[0]: 0.0328}])
    clock = iter(10.0 * t for t in range(1000))  # 10 s a poll
    lines: list[str] = []
    proc = FakeProcess(10**6)
    rb = yardstick.wait_for_robust_bounds(robust_plant, proc, say=lines.append, timeout=300,
                                          clock=lambda: next(clock), sleep=lambda s: None)
    assert proc.killed and rb.computed == 1
    still = [ln for ln in lines if ln.startswith("still waiting for the bounds: 1 of 12")]
    assert len(still) == 4  # one a minute of silence, at 60, 120, 180 and 240 s
    assert lines[-1] == ("stopped the bound computation after 300 s: 1 of 12 conditions "
                         "computed")


def test_a_failed_computation_says_how_many_it_finished(robust_plant: Plant,
                                                        monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    names = yardstick._robust_plants(robust_plant)[0]
    _fake_cache(monkeypatch, names, [{}, {names[0]: 0.0328}])
    clock = iter(float(t) for t in range(1000))
    lines: list[str] = []
    yardstick.wait_for_robust_bounds(robust_plant, FakeProcess(1, status=2),
                                     say=lines.append, clock=lambda: next(clock),
                                     sleep=lambda s: None)
    assert lines[-1] == ("the bound computation ended with status 2: 1 of 12 conditions "
                         "computed (halfcar-tune bound --scenario paper-robust says why)")


def test_run_prints_the_progress_lines_on_stderr(robust_plant: Plant,
                                                 monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """The run's wait goes through wait_for_robust_bounds, the cli's lines on stderr."""
    from halfcar_tune.cli import run as cli
    from halfcar_tune.study.engine import runner

    names = yardstick._robust_plants(robust_plant)[0]
    _fake_cache(monkeypatch, names, [{}, {n: 0.05 for n in names}])
    monkeypatch.setattr(yardstick.time, "sleep", lambda s: None)
    runner.wait_for_bound(robust_plant, FakeProcess(1), say=cli.say)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("halfcar-tune: waiting for the per-condition LMI bounds: 0 of 12")
    assert [ln.split(":")[1].strip() for ln in err[1:]] == [
        f"bound {k} of 12" for k in range(1, 13)]
