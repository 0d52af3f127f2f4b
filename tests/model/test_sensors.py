"""The sensor catalogue and the [sensors] block."""

from __future__ import annotations

import pytest

from halfcar_tune.errors import ParameterError, ScenarioError
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.model.sensors import SENSORS, SensorSet, parse_sensors


def test_parse_and_sample_variance() -> None:
    s = parse_sensors({"sample_rate": 500, "delay_samples": 1,
                       "noise": {"travel1": 1e-5, "pitch_rate": 2e-4}})
    assert s.names == ("travel1", "pitch_rate")
    assert s.units == ("m", "rad/s")
    assert s.sample_time == pytest.approx(2e-3)
    assert s.sample_variances() == pytest.approx((1e-10 * 250, 4e-8 * 250), rel=1e-12)


@pytest.mark.parametrize(("table", "field"), [
    ({"sample_rate": 500, "noise": {"wheel_speed": 1.0}}, "sensors.noise.wheel_speed"),
    ({"sample_rate": 500, "noise": {"travel1": -1e-5}}, "sensors.noise.travel1"),
    ({"sample_rate": 500, "noise": {"travel1": 0.0}}, "sensors.noise.travel1"),
    ({"sample_rate": 0, "noise": {"travel1": 1e-5}}, "sensors.sample_rate"),
    ({"sample_rate": -5, "noise": {"travel1": 1e-5}}, "sensors.sample_rate"),
    ({"noise": {"travel1": 1e-5}}, "sensors.sample_rate"),
    ({"sample_rate": 500, "delay_samples": 1.5, "noise": {"travel1": 1e-5}},
     "sensors.delay_samples"),
    ({"sample_rate": 500, "delay_samples": -1, "noise": {"travel1": 1e-5}},
     "sensors.delay_samples"),
    ({"sample_rate": 500, "noise": {}}, "sensors.noise"),
    ({"sample_rate": 500, "rate": 3, "noise": {"travel1": 1e-5}}, "sensors.rate"),
])
def test_bad_blocks_name_the_field(table: dict, field: str) -> None:
    with pytest.raises(ParameterError) as info:
        parse_sensors(table)
    msg = str(info.value)
    assert field in msg and "\n" not in msg


def test_paper_sensors_scenario() -> None:
    s = load_scenario("paper-sensors")
    assert s.sensors is not None
    assert s.sensors.sample_rate == 500 and s.sensors.delay_samples == 1
    assert set(s.sensors.names) <= set(SENSORS)
    assert load_scenario("paper").sensors is None


def test_bad_block_in_a_file(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('[sensors]\nsample_rate = 500\n[sensors.noise]\nfoo = 1\n')
    with pytest.raises(ScenarioError, match=r"sensors\.noise\.foo: unknown sensor"):
        load_scenario(path)


def test_identity_differs_with_sensors() -> None:
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.store.fingerprint import digest, model_identity, scenario_from_identity

    a = model_identity(prepare("paper"), {})
    b = model_identity(prepare("paper-sensors"), {})
    assert digest(a) != digest(b)
    rebuilt = scenario_from_identity(b, name="x")
    assert rebuilt.sensors == load_scenario("paper-sensors").sensors
    assert SensorSet(noise=(("travel1", 1e-5),), sample_rate=500).delay_samples == 0
