"""`halfcar-tune verify`: #100 of the main job fails and says why; Table 5 ADM's result."""

from __future__ import annotations

import json

from tests.helpers import cli

W100 = ("x=0.0060278424227622465,theta=999.9951520536031,xp1=0.1067463964650017,"
        "xp2=999.9443788744669,xt1=2.5218268991286847,xt2=0.001186195063245457,"
        "xp1_acc=18.912169947502473,xp2_acc=18.605983430127797,f1=0.0017508022134676904,"
        "f2=0.03857109003973819")
SHORT = ("--realisations", "3", "--duration", "60")


def test_best_comfort_design_100_fails_with_saturation() -> None:
    """Today's best-comfort design #100 (linear comfort 0.034, force x90 exactly 500 N): with
    the actuators clipped at 500 N it saturates nearly all the time, its seat accelerations
    reach some 30 times the limit, and a bump leaves it in a limit cycle."""
    r = cli("verify", "--method", "adm", "--weights", W100, "--json", "--event", "bump",
            *SHORT)
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert out["passes"] is False
    assert out["saturated_fraction"]["f1"] > 0.9 and out["saturated_fraction"]["f2"] > 0.9
    assert out["linear_x90"]["xp1_acc"] < 0.01
    assert out["simulated_x90"]["xp2_acc"] > 5.0  # m/s^2, limit 0.2
    text = " ".join(out["reasons"])
    assert "xp2_acc" in text and "saturates" in text and "limit cycle" in text
    assert out["events"][0]["limit_cycle"] is True
    for key in ("design", "linear_x90", "simulated_x90", "ci", "saturated_fraction",
                "lift_off_fraction", "stop_hits", "events", "passes", "reasons"):
        assert key in out


def test_table5_adm_text_and_exit_status() -> None:
    """Table 5 ADM passes the random road and the bump (exit 0); the default events include
    the 5 cm step, after which it holds 515 N > 500 N: it fails there (exit 1)."""
    ok = cli("verify", "--event", "bump", *SHORT)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "passes" in ok.stdout and "ISO 2631-1 xp1" in ok.stdout
    step = cli("verify", "--event", "step", *SHORT)
    assert step.returncode == 1
    assert "steady force f1" in step.stdout


def test_bad_input_is_one_line_exit_2() -> None:
    for args in (("--realisations", "1"), ("--weights", "x=oops"), ("--trial", "3"),
                 ("--scenario", "nope"), ("--event", "kerb"), ("--duration", "-5")):
        r = cli("verify", *args)
        assert r.returncode == 2, args
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr


def test_verify_on_a_sensors_scenario_runs_the_lqg_controller(tmp_path) -> None:
    """On paper-sensors `verify` runs the sampled LQG controller (the default there): the
    plain LQG controller of Table 5 fails (exit 1: its 7.98 s mode); with paper-sensors' [lqg]
    structure (recovery, washout, travel stiffness: issue 28 item 4) it settles, with a
    steady force of a few N, and fails only its disk margin; `--controller lqg` on a
    scenario without sensors is one line, exit 2."""
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / "halfcar_tune" / "scenarios"
            / "paper-sensors.toml").read_text()
    plain = re.sub(r"^\[lqg\].*?(?=^\[robustness\])", "", text, flags=re.M | re.S)
    assert "recovery_force" not in plain
    (tmp_path / "plain.toml").write_text(plain)
    args = ("--realisations", "2", "--duration", "20", "--event", "step", "--json")
    p = cli("verify", "--scenario", str(tmp_path / "plain.toml"), *args)
    assert p.returncode == 1, p.stderr
    data = json.loads(p.stdout)
    assert data["design"].endswith("the sampled LQG controller of its 7 sensors")
    assert any(r.startswith("robustness: the slowest mode's time constant 7.98 s")
               for r in data["reasons"]), data["reasons"]
    p = cli("verify", "--scenario", "paper-sensors", *args)
    robust = json.loads(p.stdout)
    # Table 5's weights are not a design the search offers: their disk margin, 0.621, is
    # below paper-sensors' 0.67, and that is the only reason
    assert p.returncode == 1
    assert [r.split(" (")[0] for r in robust["reasons"]] == ["robustness: disk margin alpha "
                                                             "0.621"]
    step = robust["events"][0]
    assert step["settling_time"] is not None
    assert max(abs(f) for f in step["steady_force"].values()) < 10.0  # N: -1.4 / -1.9 measured
    bad = cli("verify", "--scenario", "paper", "--controller", "lqg", "--no-events")
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].endswith("(see docs/sensors.md)")
    assert "Traceback" not in bad.stderr
