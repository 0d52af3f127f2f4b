"""Issue 26 item 16: ``verify`` gives one verdict with every reason; a passing design whose
event has not settled is not said to "settle". Failed on 0fb6274: "ramp ... not settled", then
"passes: ... every event settles" (LQG #197)."""

from __future__ import annotations

import dataclasses

import pytest

from halfcar_tune.cli.app import main
from halfcar_tune.study.verification import verify as verify_mod


@pytest.fixture
def unsettled(monkeypatch):
    """``verify_design`` as it is, with the first event's settling time taken away (not
    settled by the final window); its verdict left as computed."""
    real = verify_mod.verify_design

    def fake(*args, **kw):
        v = real(*args, **kw)
        events = (dataclasses.replace(v.events[0], settling_time=None), *v.events[1:])
        return dataclasses.replace(v, events=events)

    monkeypatch.setattr(verify_mod, "verify_design", fake)


def _verify(capsys, *extra: str) -> tuple[int, str]:
    """Enough realisations that the pass is decided with 95 % confidence (issue 26 item 4:
    with 2 of 2 s the half-width is about the limit itself)."""
    rc = main(["verify", "--scenario", "paper", "--controller", "state", "--realisations",
               "6", "--duration", "10", "--event", "bump", *extra])
    return rc, capsys.readouterr().out


def test_a_pass_with_an_unsettled_event_does_not_say_it_settles(unsettled, capsys) -> None:
    rc, out = _verify(capsys)
    assert rc == 0, out
    assert "not settled" in out
    verdict = [line for line in out.splitlines() if line.startswith(("passes", "FAILS"))]
    assert len(verdict) == 1
    assert "every event settles" not in out
    assert "bump" in verdict[0] and "not settled" in verdict[0]


def test_a_settled_pass_says_so(capsys) -> None:
    rc, out = _verify(capsys)
    assert rc == 0, out
    verdict = [line for line in out.splitlines() if line.startswith(("passes", "FAILS"))]
    assert len(verdict) == 1 and "every event settles" in verdict[0]
