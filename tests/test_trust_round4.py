"""Issue 26 (trust, round 4), items 5-10, 15, 17 and the nits: out-of-range hardware and
``verify`` options refused with one line and exit 2 before any heavy work, a diverged event
written as JSON ``null``, a bound cache that is no regular file or too large refused, the
bound's provenance and its certificate said as they are, SIGTERM said as it is.

Each test failed on 0fb6274 (the hang cases by their subprocess timeout) before its fix."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from halfcar_tune.errors import ParameterError, ScenarioError
from halfcar_tune.model.events import RoadEvent
from halfcar_tune.model.hardware import MAX_BANDWIDTH, Actuator
from halfcar_tune.model.scenario import bundled_scenario, load_scenario
from halfcar_tune.model.sensors import MAX_DELAY_SAMPLES

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, timeout: float = 120, env: dict[str, str] | None = None,
            cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "halfcar_tune.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout, env=env)


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    """The single stderr line of a refused command (status 2, no traceback, no warning)."""
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr
    return lines[0]


# ----------------------------------------------------------------------------- item 7
def _with_actuator(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "lag.toml"
    p.write_text(f"[actuator]\nmax_force = 500.0\n{body}\n")
    return p


@pytest.mark.parametrize("value", ["1e6", "1e12", "1e300", "0.01"])
def test_bandwidth_outside_its_physical_range_is_refused_on_loading(tmp_path: Path,
                                                                   value: str) -> None:
    p = _with_actuator(tmp_path, f"bandwidth = {value}")
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: actuator.bandwidth must be from 0.1 to {MAX_BANDWIDTH:g} Hz")
    assert f"got {float(value)!r} Hz" in msg and "\n" not in msg


def test_bandwidth_at_its_limits_is_accepted() -> None:
    assert Actuator(bandwidth=MAX_BANDWIDTH).bandwidth == MAX_BANDWIDTH == 1000.0
    assert Actuator(bandwidth=0.1).bandwidth == 0.1


def test_a_huge_bandwidth_is_one_line_before_any_simulation(tmp_path: Path) -> None:
    """It was a MemoryError traceback after 96 s (1e12), or a misleading Riccati error after
    39 s (1e6); the timeout turns the old behaviour into a failure."""
    p = _with_actuator(tmp_path, "bandwidth = 1e12")
    line = one_line_error(run_cli("verify", "--scenario", str(p), "--no-events",
                                  "--realisations", "2", "--duration", "10", timeout=60))
    assert "actuator.bandwidth must be from 0.1 to 1000 Hz" in line


def _sensors_with_delay(tmp_path: Path, delay: int) -> Path:
    src = bundled_scenario("paper-sensors")
    assert src is not None
    text = src.read_text()
    assert "delay_samples = 1 " in text
    p = tmp_path / "slow.toml"
    p.write_text(text.replace("delay_samples = 1 ", f"delay_samples = {delay} ", 1))
    return p


@pytest.mark.parametrize("delay", [MAX_DELAY_SAMPLES + 1, 1000, 100000, 1000000000])
def test_delay_samples_above_its_range_is_refused_on_loading(tmp_path: Path,
                                                            delay: int) -> None:
    p = _sensors_with_delay(tmp_path, delay)
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert str(info.value) == (
        f"{p}: sensors.delay_samples must be a whole number from 0 to {MAX_DELAY_SAMPLES} "
        f"(a computation delay longer than that is a controller too fast for its processor: "
        f"lower sensors.sample_rate), got {delay}")


def test_delay_samples_at_its_limit_loads(tmp_path: Path) -> None:
    s = load_scenario(_sensors_with_delay(tmp_path, MAX_DELAY_SAMPLES))
    assert s.sensors is not None and s.sensors.delay_samples == MAX_DELAY_SAMPLES == 10


def test_a_huge_delay_is_one_line_not_a_hang(tmp_path: Path) -> None:
    """delay_samples = 100000 hung (killed at 300 s)."""
    p = _sensors_with_delay(tmp_path, 100000)
    line = one_line_error(run_cli("evaluate", "--scenario", str(p), timeout=60))
    assert "sensors.delay_samples must be a whole number from 0 to 10" in line


# ----------------------------------------------------------------------------- item 8
VERIFY_QUICK = ("verify", "--realisations", "2", "--duration", "10")


@pytest.mark.parametrize(("args", "culprit"), [
    (("--duration", "1e-9"), "--duration: must be from 1 to 3600 s"),
    (("--realisations", "100000", "--duration", "0.001"),
     "--realisations: must be from 2 to 1000"),
    (("--realisations", "3", "--duration", "0.001"), "--duration: must be from 1 to 3600 s"),
    (("--duration", "1e9"), "--duration: must be from 1 to 3600 s"),
    (("--realisations", "100000"), "--realisations: must be from 2 to 1000"),
    (("--event", "bump", "--event-speed", "1e-6"), "--event-speed: must be from 1 to 100 m/s"),
    (("--event", "bump", "--event-speed", "1e300"), "--event-speed: must be from 1 to 100 m/s"),
    (("--event", "ramp", "--event-length", "1e300"), "--event-length: must be at most 100 m"),
    (("--event", "bump", "--event-height", "1e300"), "--event-height: must be at most 0.5 m"),
    (("--event", "bump", "--event-height", "10"), "--event-height: must be at most 0.5 m"),
])
def test_verify_options_out_of_range_are_usage_errors(args: tuple[str, ...],
                                                      culprit: str) -> None:
    """They passed the argument check and crashed with exit 1 (IndexError, MemoryError,
    ValueError), which verify documents as "the design fails"."""
    line = one_line_error(run_cli("verify", *args, timeout=60))
    assert culprit in line


@pytest.mark.parametrize(("field", "value", "why"), [
    ("height", 0.6, "height must be at most 0.5 m"),
    ("length", 101.0, "length must be at most 100 m"),
    ("speed", 0.5, "speed must be from 1 to 100 m/s"),
    ("speed", 101.0, "speed must be from 1 to 100 m/s"),
])
def test_road_event_outside_its_physical_range(field: str, value: float, why: str) -> None:
    with pytest.raises(ParameterError) as info:
        RoadEvent("bump", **{field: value})
    assert str(info.value).startswith(f"event bump: {why}")


# ----------------------------------------------------------------------------- item 17
def test_no_events_with_an_event_is_refused() -> None:
    """It silently ran no event."""
    line = one_line_error(run_cli("verify", "--no-events", "--event", "step"))
    assert line == ("halfcar-tune: error: verify: give either --no-events or --event, "
                    "not both")


def test_a_sharp_step_of_length_0_is_accepted() -> None:
    """A step's default length is 0, and --event-length 0 was refused."""
    r = run_cli(*VERIFY_QUICK, "--event", "step", "--event-length", "0", "--json")
    assert r.returncode in (0, 1), r.stderr
    (ev,) = json.loads(r.stdout)["events"]
    assert (ev["kind"], ev["length"], ev["height"]) == ("step", 0.0, 0.05)


def test_length_0_for_a_bump_is_still_refused() -> None:
    line = one_line_error(run_cli("verify", "--event", "bump", "--event-length", "0"))
    assert "event bump: length must be positive, got 0.0 m" in line


# ----------------------------------------------------------------------------- item 15
def test_a_diverged_event_is_json_null_and_said_so() -> None:
    """A height no scenario allows, forced past the check, diverges at once: its JSON had
    bare NaN (not JSON, RFC 8259), and its reason read "limit cycle ... +-nan N"."""
    import numpy as np

    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.study.verification.verify import VerifySettings, verify_design

    plant = prepare("paper")
    ev = RoadEvent("step")
    object.__setattr__(ev, "height", 1e300)
    v = verify_design(plant, make_design(plant, "adm", plant.scenario.weights).K,
                      rng=np.random.default_rng(0), label="adm",
                      settings=VerifySettings(realisations=2, duration=10.0, events=(ev,)))
    text = json.dumps(v.to_dict(), allow_nan=False)  # raises on NaN or infinity
    (e,) = json.loads(text)["events"]
    assert e["diverged"] is True
    assert e["residual_swing"] == {"f1": None, "f2": None}
    assert not v.passes
    assert any(r.startswith("step 1e+300 m x 0 m at 20 m/s: the simulation diverged")
               for r in v.reasons), v.reasons
    assert not any("nan" in r for r in v.reasons), v.reasons


# ----------------------------------------------------------------------------- nits
def test_an_overflowing_weight_in_verify_is_one_line_naming_it() -> None:
    """--weights x=1e308 printed a numpy RuntimeWarning before its error."""
    line = one_line_error(run_cli(*VERIFY_QUICK, "--no-events", "--weights", "x=1e308"))
    assert line.startswith("halfcar-tune: error: weights: x = 1e+308")


# ----------------------------------------------------------------------------- item 9
def _bound_env(cache: Path) -> dict[str, str]:
    import os

    return {**os.environ, "HALFCAR_BOUND_CACHE": str(cache)}


@pytest.mark.parametrize("no_bound", [False, True])
def test_a_fifo_as_the_bound_cache_is_refused_not_a_hang(tmp_path: Path,
                                                         no_bound: bool) -> None:
    """``bound`` hung reading it (also with HALFCAR_NO_BOUND=1)."""
    import os

    fifo = tmp_path / "cache.json"
    os.mkfifo(fifo)
    env = _bound_env(fifo)
    if no_bound:
        env["HALFCAR_NO_BOUND"] = "1"
    r = run_cli("bound", "--scenario", "paper", timeout=60, env=env)
    line = one_line_error(r)
    assert line == (f"halfcar-tune: error: bound cache {fifo}: not a regular file; "
                    "HALFCAR_BOUND_CACHE names the cache, a JSON file")


def test_a_bound_cache_too_large_is_refused_unread(tmp_path: Path) -> None:
    from halfcar_tune.errors import StudyError
    from halfcar_tune.study.yardsticks.yardstick import MAX_CACHE_BYTES, read_cache

    big = tmp_path / "cache.json"
    with big.open("wb") as f:
        f.truncate(MAX_CACHE_BYTES + 1)
    with pytest.raises(StudyError) as info:
        read_cache(big)
    assert str(info.value) == (f"bound cache {big}: {MAX_CACHE_BYTES + 1} bytes, more than a "
                               f"bound cache may hold ({MAX_CACHE_BYTES} bytes); not read")
    assert MAX_CACHE_BYTES == 16 << 20


def test_run_refuses_a_fifo_as_the_bound_cache_before_its_search(tmp_path: Path) -> None:
    """``run`` hung after its summary (also with HALFCAR_NO_BOUND=1); now it refuses before
    the study is touched: no storage is left behind."""
    import os

    fifo = tmp_path / "cache.json"
    os.mkfifo(fifo)
    env = {**_bound_env(fifo), "HALFCAR_NO_BOUND": "1"}
    db = tmp_path / "s.db"
    r = run_cli("run", "--trials", "2", "--storage", f"sqlite:///{db}", "--study-name", "t",
                "--out", str(tmp_path / "out"), timeout=120, env=env, cwd=tmp_path)
    assert one_line_error(r).endswith(f"bound cache {fifo}: not a regular file; "
                                      "HALFCAR_BOUND_CACHE names the cache, a JSON file")
    assert not db.exists() and not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- item 10
def test_sigterm_outside_the_search_exits_130_and_says_so() -> None:
    """SIGTERM outside the search (the front verification of a run, or a verify) killed the
    process with 143 and no line, while run --help promises 130 for SIGINT or SIGTERM."""
    import signal
    import time

    p = subprocess.Popen([sys.executable, "-m", "halfcar_tune.cli", "verify", "--no-events",
                          "--realisations", "60"],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4.0)  # past the imports, inside the simulation (60 x 600 s: some 20 s)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, (p.returncode, err)
    assert err.strip().splitlines()[-1] == "halfcar-tune: stopped by SIGTERM"
    assert "Traceback" not in err
