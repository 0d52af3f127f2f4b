"""Issue 26 item 23: the report's yardstick paragraph says what limits each rung of the
ladder holds, instead of reading the gaps as what the road preview and the weight
parametrisation cost while the rungs hold different limits. Failed on 0fb6274."""

from __future__ import annotations

from types import SimpleNamespace

from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.output.report import _yardstick
from tests.helpers import paper_text_without_buildable


def _text(scenario) -> str:
    data = SimpleNamespace(
        yardstick_notes=(), best_feasible_comfort=0.3196, comfort="raw", scenario=scenario,
        bound=SimpleNamespace(feasible=True, comfort=0.032786, status="optimal"),
        direct=SimpleNamespace(status="feasible", comfort=0.0329, spectral_abscissa=-1.2),
        table3_bound=None)
    return "".join(span.text for span in _yardstick(data))


def test_rungs_with_buildability_limits_say_what_each_holds() -> None:
    text = _text(load_scenario("paper"))
    assert "The first gap is what seeing the road would add" not in text
    # issue 29: the bound holds Table 3 and the x90 caps and says what it relaxes; the
    # direct rung and the search's best hold the same limits, every one of the search
    assert ("the LMI bound holds the Table 3 limits and the x90 caps (travel1, travel2, "
            "tyre1, tyre2, saturation); it relaxes min_damping, step_height, noise_force, "
            "[robustness], which are not convex in its programme; the direct-gain optimum "
            "and the best design of the search hold every limit of the search") in text


def test_rungs_on_one_set_of_limits_keep_the_gap_reading(tmp_path) -> None:
    path = tmp_path / "nb.toml"
    path.write_text(paper_text_without_buildable())
    text = _text(load_scenario(path))
    assert "Every rung holds the same limits (Table 3)" in text
    assert "the first gap is what seeing the road would add" in text


def test_the_bound_with_the_caps_names_the_table3_bound_beside_it() -> None:
    data = SimpleNamespace(
        yardstick_notes=(), best_feasible_comfort=0.1716, comfort="raw",
        scenario=load_scenario("paper"),
        bound=SimpleNamespace(feasible=True, comfort=0.1124, status="optimal"),
        direct=SimpleNamespace(status="feasible", comfort=0.17107, spectral_abscissa=-0.743),
        table3_bound=SimpleNamespace(feasible=True, comfort=0.032786))
    text = "".join(span.text for span in _yardstick(data))
    assert "reaches a comfort below 0.1124 (LMI bound with the x90 caps, status optimal)" in text
    assert f"with the Table 3 limits alone it is 0.032786; the best design is " \
           f"{0.1716 / 0.032786:.3f} times it" in text
    assert "1.527 times the bound" in text
