"""Issue 26 item 20 (second half): a run of ``paper-sensors``, which drops ``paper``'s
``noise_force`` cap, says so in its summary. Failed on 0fb6274: not a word."""

from __future__ import annotations

from halfcar_tune.cli.app import main


def _run(tmp_path, capsys, scenario: str) -> str:
    rc = main(["run", "--scenario", scenario, "--trials", "2", "--no-refine", "--no-report",
               "--quiet", "--storage", f"sqlite:///{tmp_path / 's.db'}", "--out",
               str(tmp_path / "out")])
    assert rc == 0
    return capsys.readouterr().out


def test_paper_sensors_says_it_has_no_noise_force_cap(tmp_path, capsys) -> None:
    out = _run(tmp_path, capsys, "paper-sensors")
    lines = [ln for ln in out.splitlines() if "noise_force" in ln]
    assert len(lines) == 1, out
    assert "no noise_force cap" in lines[0] and "paper-sensors" in lines[0]
    assert "sensors' real noise" in lines[0]


def test_paper_with_its_cap_says_nothing_of_it(tmp_path, capsys) -> None:
    out = _run(tmp_path, capsys, "paper")
    assert "no noise_force cap" not in out
