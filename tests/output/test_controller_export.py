"""controller.json and controller.h: the C header computes what the Python controller does."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.compute.lqg import evaluate_lqg, lqg_design
from halfcar_tune.compute.sampled import sample_plant
from halfcar_tune.output.controller import write_controller


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    plant = prepare("paper-sensors")
    sp = sample_plant(plant, plant.scenario.sensors, wk=False)
    ctrl = lqg_design(sp, make_design(plant, "adm"))
    ev = evaluate_lqg(sp, ctrl)
    out = tmp_path_factory.mktemp("ctrl")
    write_controller(out, ctrl, scenario="paper-sensors",
                     weights=plant.scenario.weights.as_dict(), x90=ev.x90)
    return out, ctrl


def test_json_keys(exported) -> None:
    out, ctrl = exported
    data = json.loads((out / "controller.json").read_text())
    assert set(data) == {"sample_time", "delay_samples", "A", "B", "C", "D", "inputs",
                         "outputs", "units", "scenario", "weights", "x90", "source"}
    assert data["sample_time"] == pytest.approx(2e-3) and data["delay_samples"] == 1
    np.testing.assert_array_equal(np.array(data["A"]), ctrl.A)
    assert data["units"]["f1"] == "N" and data["units"]["travel1"] == "m"


def test_c_header_matches_python(exported, tmp_path) -> None:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not on PATH: the C header cannot be compiled here")
    out, ctrl = exported
    rng = np.random.default_rng(11)
    ny = ctrl.B.shape[1]
    scale = np.array([1e-3 if u == "m" else 0.5 if u == "m/s^2" else 0.05
                      for u in ctrl.input_units])
    y = rng.standard_normal((400, ny)) * scale
    (tmp_path / "y.txt").write_text("\n".join(" ".join(f"{v:.17g}" for v in row) for row in y))
    (tmp_path / "main.c").write_text(f"""#include <stdio.h>
#include "{out / 'controller.h'}"
int main(void) {{
    lqg_state s; double y[LQG_NY], u[LQG_NU]; int j;
    FILE *f = fopen("{tmp_path / 'y.txt'}", "r");
    lqg_init(&s);
    for (;;) {{
        for (j = 0; j < LQG_NY; ++j) if (fscanf(f, "%lf", &y[j]) != 1) return 0;
        lqg_step(&s, y, u);
        printf("%.17g %.17g\\n", u[0], u[1]);
    }}
}}
""")
    exe = tmp_path / "main"
    subprocess.run([gcc, "-std=c99", "-O0", "-Wall", "-Werror", "-o", str(exe),
                    str(tmp_path / "main.c")], check=True, capture_output=True)
    run = subprocess.run([str(exe)], check=True, capture_output=True, text=True)
    uc = np.array([[float(v) for v in line.split()] for line in run.stdout.splitlines()])
    up = ctrl.simulate(y)
    assert uc.shape == up.shape
    assert np.abs(uc - up).max() <= 1e-9 * max(1.0, np.abs(up).max())


def test_cli_controller_is_the_searched_one_with_the_actuator_lag(tmp_path) -> None:
    """`halfcar-tune controller` exports the controller the search designs and stores: on a
    scenario with `[actuator] bandwidth` the lag is in its model (two more states), and its
    x90 are those a trial of the same weights stores. Failed on the main of 2026-12-17: the
    lag was ignored, and the controller came from the solved continuous
    design instead of the weights' problem (the lag's force states replace the held force in
    the command buffer, so the size is the same)."""
    import re
    from pathlib import Path

    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.engine.objectives import lqg_controller, measure, sampled_plant
    from tests.helpers import cli

    text = (Path(__file__).parents[2] / "halfcar_tune" / "scenarios"
            / "paper-sensors.toml").read_text()
    text = re.sub(r"^max_force = 500\.0.*$", "max_force = 500.0\nbandwidth = 15.0", text,
                  flags=re.M)
    path = tmp_path / "lag.toml"
    path.write_text(text)
    p = cli("controller", "--scenario", str(path), "--out", str(tmp_path / "c"))
    assert p.returncode == 0, p.stderr
    data = json.loads((tmp_path / "c" / "controller.json").read_text())
    plant = prepare(load_scenario(path))
    sp = sampled_plant(plant)
    ref = lqg_controller(plant, "adm", plant.scenario.weights, sp)  # with its [lqg]
    assert np.array(data["A"]).shape == ref.A.shape
    np.testing.assert_allclose(np.array(data["A"]), ref.A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.array(data["D"]), ref.D, rtol=1e-12, atol=1e-12)
    # and it is not the ideal actuator's controller
    ideal = lqg_controller(plant, "adm", plant.scenario.weights,
                           sample_plant(plant, plant.scenario.sensors, wk=False))
    assert np.abs(ideal.D - ref.D).max() > 0.01 * np.abs(ref.D).max()
    stored = measure(plant, "adm", plant.scenario.weights, controller="lqg").x90
    for v in ("xp1_acc", "f1", "x"):
        assert data["x90"][v] == pytest.approx(stored[v], rel=1e-12)


def test_a_unit_that_uses_only_the_step_function_compiles_cleanly(exported, tmp_path) -> None:
    """Issue 30, header hygiene: a translation unit that includes the header and calls only
    ``lqg_step`` compiles with ``-Wall -Wextra -Werror -pedantic`` (failed on 0fb6274: the
    unused ``static void lqg_init``)."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not on PATH: the C header cannot be compiled here")
    out, _ = exported
    (tmp_path / "step.c").write_text(f"""#include "{out / 'controller.h'}"
void control(lqg_state *s, const double *y, double *u);
void control(lqg_state *s, const double *y, double *u) {{ lqg_step(s, y, u); }}
""")
    r = subprocess.run([gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c",
                        "-o", str(tmp_path / "step.o"), str(tmp_path / "step.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
