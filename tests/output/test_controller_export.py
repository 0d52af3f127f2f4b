"""Issue 30: the export an ECU team and a simulation team take as it is. The files of
``controller --out`` on paper-sensors (LQG) and on paper (a state feedback), each loaded
back with the tool of its ecosystem and checked against the Python law: the C header
compiled with -Werror and replayed on the test vectors in double and float, the .mat file,
python-control's systems, and the FMU simulated with fmpy."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune import load_controller
from halfcar_tune.compute.controller_law import ControllerLaw, run_law
from halfcar_tune.compute.evaluate import LAMBDA90, evaluate_design, make_design, prepare
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.errors import ParameterError
from halfcar_tune.output.controller import FORMAT
from tests.helpers import cli

pytestmark = pytest.mark.xdist_group("controller_export")

GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc is not on PATH: the C code cannot be "
                               "compiled here")


def _law(out: Path) -> ControllerLaw:
    return load_controller(out / "controller.json")


@pytest.fixture(scope="module")
def lqg_export(tmp_path_factory):
    out = tmp_path_factory.mktemp("lqg")
    p = cli("controller", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out, json.loads((out / "controller.json").read_text()), p.stdout


@pytest.fixture(scope="module")
def sf_export(tmp_path_factory):
    out = tmp_path_factory.mktemp("sf")
    p = cli("controller", "--scenario", "paper", "--sample-rate", "1000", "--delay-samples",
            "1", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out, json.loads((out / "controller.json").read_text()), p.stdout


@pytest.fixture(params=["lqg", "sf"])
def export(request, lqg_export, sf_export):
    return lqg_export if request.param == "lqg" else sf_export


def test_the_set_and_its_metadata(export) -> None:
    out, data, _ = export
    assert data["format"] == FORMAT
    names = {"controller.json", "controller.h", "controller_vectors.json", "controller.mat"}
    if GCC is not None:
        names.add("controller.fmu")
    if data["kind"] == "lqg":  # and the speed schedule: 15 to 25 m/s in steps of 1 m/s
        names |= {"schedule.json"} | {f"speed-{v}" for v in range(15, 26) if v != 20}
        for v in (15, 25):
            assert {p.name for p in (out / f"speed-{v}").iterdir()} == names & {
                "controller.json", "controller.h", "controller_vectors.json", "controller.mat",
                "controller.fmu"}
    assert {p.name for p in out.iterdir()} == names
    assert data["generator"]["name"] == "halfcar-tune" and data["generator"]["version"]
    assert len(data["model_digest"]) == 16
    for key in ("coordinates", "travel", "force", "accelerometers", "timing",
                "initialisation"):
        assert data["conventions"][key]
    assert data["max_force"] == [500.0, 500.0]
    for i in data["inputs"]:
        assert i["unit"] in ("m", "rad", "m/s", "rad/s", "m/s^2") and i["measures"]
        assert i["noise_density"] >= 0
    assert [o["name"] for o in data["outputs"]] == ["f1", "f2"]
    assert data["law"]["realisation"] == ("balanced" if data["kind"] == "lqg" else "static")
    header = (out / "controller.h").read_text()
    assert data["model_digest"] in header and "anti-windup" in header


def test_lqg_metadata_and_float32_target(lqg_export) -> None:
    """The LQG design reads the scenario's seven sensors with their noise; its float32
    error on the verification roads is within the issue's 0.1 N, where the design's own
    realisation errs by more than 1 N."""
    _, data, stdout = lqg_export
    assert data["kind"] == "lqg" and data["scenario"] == "paper-sensors"
    assert data["sample_time"] == pytest.approx(2e-3) and data["delay_samples"] == 1
    noise = {i["name"]: i["noise_density"] for i in data["inputs"]}
    assert noise["travel1"] == pytest.approx(5e-6) and noise["body_acc1"] > 0
    p = data["precision"]
    assert p["samples"] > 5000 and set(p["roads"]) >= {"bump", "step", "random"}
    assert max(p["float32_error_N"]) <= 0.1
    assert max(p["float64_error_N"]) <= 1e-3
    assert max(p["design_realisation_float32_error_N"]) > 1.0
    assert max(p["closed_loop_float32_error_N"]) <= 0.1
    assert max(p["closed_loop_float64_error_N"]) <= 1e-3
    assert p["controller_stable"] and p["controller_spectral_radius"] < 1.0
    assert "anti-windup" in stdout


def test_the_vectors_are_the_law(export) -> None:
    """The vectors' commands are :func:`run_law`'s on the JSON's matrices (another reader
    of the JSON gets the same numbers), and the law holds the clip."""
    out = export[0]
    vec = json.loads((out / "controller_vectors.json").read_text())
    law = _law(out)
    assert vec["inputs"] == list(law.inputs)
    assert len(vec["sequences"]) >= 4
    for seq in vec["sequences"]:
        y = np.array(seq["y"])
        np.testing.assert_allclose(run_law(law, y).command, np.array(seq["u_float64"]),
                                   rtol=0, atol=vec["tolerance_float64_N"])
        u32 = run_law(law, y, precision="float32").command
        np.testing.assert_array_equal(u32, np.array(seq["u_float32"]))
        np.testing.assert_allclose(u32, np.array(seq["u_float64"]), rtol=0,
                                   atol=vec["tolerance_float32_N"])
        assert np.abs(np.array(seq["u_float64"])).max() <= 500.0


def _harness(header: Path, ctype: str, prefix: str) -> str:
    fmt = "%lf" if ctype == "double" else "%f"
    return f"""#include <stdio.h>
#include "{header}"
int main(void) {{
    {prefix}_state s; {ctype} y[{prefix.upper()}_NY > 0 ? {prefix.upper()}_NY : 1];
    {ctype} u[{prefix.upper()}_NU]; int j, n;
    while (scanf("%d", &n) == 1) {{
        {prefix}_init(&s);
        while (n-- > 0) {{
            for (j = 0; j < {prefix.upper()}_NY; ++j) if (scanf("{fmt}", &y[j]) != 1) return 1;
            {prefix}_step(&s, y, u);
            printf("%.17g %.17g\\n", (double)u[0], (double)u[1]);
        }}
    }}
    return 0;
}}
"""


@needs_gcc
@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_the_c_header_replays_the_vectors(export, precision, tmp_path) -> None:
    """The header of each precision, compiled with -Wall -Wextra -Werror -pedantic, replays
    every test-vector sequence from init() within the stated tolerance of the float64
    commands (0.1 N in float)."""
    out, data, _ = export
    prefix = "lqg" if data["kind"] == "lqg" else "sf"
    if precision == "float32":  # the header of the other precision, from the same design
        args = ["controller", "--precision", "float32", "--no-fmu", "--out", str(tmp_path / "h")]
        if data["kind"] == "state_feedback":
            args += ["--scenario", "paper", "--sample-rate", "1000", "--delay-samples", "1"]
        p = cli(*args)
        assert p.returncode == 0, p.stderr
        header = tmp_path / "h" / "controller.h"
    else:
        header = out / "controller.h"
    ctype = "float" if precision == "float32" else "double"
    assert f"typedef {ctype} {prefix}_real;" in header.read_text()
    (tmp_path / "main.c").write_text(_harness(header, ctype, prefix))
    exe = tmp_path / "main"
    r = subprocess.run([GCC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
                        "-o", str(exe), str(tmp_path / "main.c")], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    vec = json.loads((out / "controller_vectors.json").read_text())
    lines = []
    for seq in vec["sequences"]:
        lines.append(str(len(seq["y"])))
        lines += [" ".join(f"{v:.17g}" for v in row) for row in seq["y"]]
    run = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                         text=True, check=True)
    got = np.array([[float(v) for v in ln.split()] for ln in run.stdout.splitlines()])
    want = np.vstack([np.array(seq["u_float64"]) for seq in vec["sequences"]])
    tol = vec[f"tolerance_{precision}_N"]
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= tol
    # and the header sums as halfcar-tune's own run of that precision does, in the same
    # order: the float header gives the vectors' u_float32 to 1e-4 N (not merely 0.1 N)
    own = np.vstack([np.array(seq[f"u_{precision}"]) for seq in vec["sequences"]])
    assert np.abs(got - own).max() <= (1e-4 if precision == "float32" else tol)


@needs_gcc
def test_a_unit_that_uses_only_the_step_function_compiles_cleanly(lqg_export, tmp_path) -> None:
    """A translation unit that includes the header and calls only ``lqg_step`` compiles
    with ``-Wall -Wextra -Werror -pedantic`` (failed on 0fb6274: the unused ``static void
    lqg_init``)."""
    out, _, _ = lqg_export
    (tmp_path / "step.c").write_text(f"""#include "{out / 'controller.h'}"
void control(lqg_state *s, const double *y, double *u);
void control(lqg_state *s, const double *y, double *u) {{ lqg_step(s, y, u); }}
""")
    r = subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c",
                        "-o", str(tmp_path / "step.o"), str(tmp_path / "step.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_the_mat_file_loads_back(export) -> None:
    from scipy.io import loadmat

    out, data, _ = export
    m = loadmat(out / "controller.mat")
    law = _law(out)
    np.testing.assert_array_equal(m["A0"].reshape(law.A0.shape), law.A0)
    np.testing.assert_array_equal(m["D"], law.D)
    A = law.linear()[0]
    np.testing.assert_allclose(m["A"].reshape(A.shape), A, rtol=0,
                               atol=1e-14 * max(1.0, np.abs(A).max(initial=0.0)))
    assert m["Ts"].item() == data["sample_time"]
    assert m["delay_samples"].item() == data["delay_samples"]
    assert [str(c[0][0]) for c in m["inputs"]] == list(law.inputs)
    assert json.loads(str(m["metadata"][0]))["model_digest"] == data["model_digest"]


def test_python_control_recomputes_the_loop(lqg_export) -> None:
    """python-control's own functions on the systems of :func:`control_systems`: the closed
    loop's poles give the evaluation's spectral radius (1e-9), and its stationary covariance
    (control.dlyap, after a diagonal scaling with control.similarity_transform: the states
    span 1e6 in scale) gives the x90 of the project's structured covariance (1e-4)."""
    import control
    import scipy.linalg as sla

    from halfcar_tune import control_systems
    from halfcar_tune.study.problem.objectives import lqg_controller, sampled_plant

    out, data, _ = lqg_export
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    ev = evaluate_lqg(sp, lqg_controller(plant, "adm", plant.scenario.weights, sp))
    cs = control_systems(sp, _law(out))
    cl = cs.closed_loop
    assert cl.dt == pytest.approx(2e-3) and cs.controller.dt == cl.dt
    radius = float(np.abs(control.poles(cl)).max())
    assert radius == pytest.approx(ev.spectral_radius, abs=1e-9)
    _, (sc, _) = sla.matrix_balance(cl.A, permute=False, separate=True)
    scaled = control.similarity_transform(cl, np.diag(1 / sc))
    X = control.dlyap(scaled.A, scaled.B @ scaled.B.T)
    var = np.einsum("ij,jk,ik->i", scaled.C, X, scaled.C) + np.einsum("ij,ij->i", scaled.D,
                                                                       scaled.D)
    for i, name in enumerate(cs.responses):
        assert LAMBDA90 * math.sqrt(var[i]) == pytest.approx(ev.x90[name], rel=1e-4), name
        assert data["x90"][name] == pytest.approx(ev.x90[name], rel=1e-12)


@needs_gcc
def test_the_fmu_simulates_the_law(export) -> None:
    """fmpy simulates the FMU on each test-vector sequence: the command it outputs at each
    communication point is the law's of the sample max(delay, 1) before (the FMU delivers a
    command after its computation), to 1e-9 N."""
    fmpy = pytest.importorskip("fmpy")
    out, data, _ = export
    fmu = out / "controller.fmu"
    md = fmpy.read_model_description(str(fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    vec = json.loads((out / "controller_vectors.json").read_text())
    T = data["sample_time"]
    late = max(data["delay_samples"], 1)
    names = [f"y.{n}" for n in vec["inputs"]]
    for seq in vec["sequences"][:2]:
        y = np.array(seq["y"])
        n = y.shape[0]
        signals = np.zeros(n, dtype=[("time", np.float64)] + [(s, np.float64) for s in names])
        signals["time"] = np.arange(n) * T
        for j, s in enumerate(names):
            signals[s] = y[:, j]
        res = fmpy.simulate_fmu(str(fmu), start_time=0.0, stop_time=(n - 1) * T,
                                step_size=T, output_interval=T, input=signals,
                                output=["u.f1", "u.f2"])
        u = np.column_stack([res["u.f1"], res["u.f2"]])
        want = np.array(seq["u_float64"])
        assert u.shape[0] == n
        np.testing.assert_allclose(u[late:], want[:n - late], rtol=0, atol=1e-9)
        assert np.all(u[:late] == 0.0)


def test_the_state_feedback_is_the_design_sampled(sf_export) -> None:
    """paper's design as a sampled state feedback: its inputs are the 12 states, its law is
    u = clip(-K x), and at
    5 kHz with no delay the sampled loop's x90 are the continuous design's within 1 %. The
    law has no state: the delay is the timing of the car (the command of sample k acts from
    k + 1), not of the law."""
    out, data, stdout = sf_export
    assert data["kind"] == "state_feedback" and data["law"]["states"] == 0
    assert [i["name"] for i in data["inputs"]][:2] == ["x", "theta"]
    plant = prepare("paper")
    d = make_design(plant, "adm")
    np.testing.assert_allclose(np.array(data["law"]["D"]), -d.K, rtol=1e-12)
    p = cli("controller", "--scenario", "paper", "--sample-rate", "5000", "--no-fmu",
            "--out", str(out.parent / "fast"))
    assert p.returncode == 0, p.stderr
    fast = json.loads((out.parent / "fast" / "controller.json").read_text())
    cont = evaluate_design(plant, d).x90
    for v in ("xp1_acc", "xp2_acc", "x", "f1", "travel2"):
        assert fast["x90"][v] == pytest.approx(cont[v], rel=0.01), v
    assert "state feedback on the 12 states" in stdout


def test_a_state_feedback_rate_and_its_errors(tmp_path) -> None:
    """Without [sensors] or --sample-rate the state feedback runs at 1000 Hz with no delay
    (said in the first line); a bad rate or delay, or a rate for an LQG controller, is one
    line naming the option, exit 2, nothing written."""
    p = cli("controller", "--scenario", "paper", "--no-fmu", "--out", str(tmp_path / "ok"))
    assert p.returncode == 0, p.stderr
    assert "at 1000 Hz, delay 0 samples" in p.stdout.splitlines()[0]
    for args, word in ((["--scenario", "paper", "--sample-rate", "nan"], "--sample-rate"),
                       (["--scenario", "paper", "--sample-rate", "-5"], "--sample-rate"),
                       (["--scenario", "paper", "--delay-samples", "99"], "--delay-samples"),
                       (["--sample-rate", "1000"], "state feedback")):
        out = tmp_path / "x"
        p = cli("controller", *args, "--out", str(out))
        assert p.returncode == 2 and word in p.stderr, (args, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
        assert not out.exists()


def test_cli_controller_is_the_searched_one_with_the_actuator_lag(tmp_path) -> None:
    """`halfcar-tune controller` exports the controller the search designs and stores: on a
    scenario with `[actuator] bandwidth` the lag is in its model, and its x90 are those a
    trial of the same weights stores. Failed on the main of 2026-12-17: the lag was ignored,
    and the controller came from the solved continuous design instead of the weights'
    problem. The exported law (balanced) computes what the searched controller's does."""
    import re

    from halfcar_tune.compute.controller_law import law_of
    from halfcar_tune.compute.sampled import sample_plant
    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.problem.objectives import lqg_controller, measure, sampled_plant

    text = (Path(__file__).parents[2] / "halfcar_tune" / "scenarios"
            / "paper-sensors.toml").read_text()
    text = re.sub(r"^max_force = 500\.0.*$", "max_force = 500.0\nbandwidth = 15.0", text,
                  flags=re.M)
    path = tmp_path / "lag.toml"
    path.write_text(text)
    p = cli("controller", "--scenario", str(path), "--no-fmu", "--out", str(tmp_path / "c"))
    assert p.returncode == 0, p.stderr
    data = json.loads((tmp_path / "c" / "controller.json").read_text())
    plant = prepare(load_scenario(path))
    sp = sampled_plant(plant)
    ref = lqg_controller(plant, "adm", plant.scenario.weights, sp)  # with its [lqg]
    y = np.random.default_rng(5).standard_normal((300, len(ref.inputs))) * 1e-2
    want = run_law(law_of(ref, (500.0, 500.0)), y).command
    np.testing.assert_allclose(run_law(_law(tmp_path / "c"), y).command, want, rtol=0,
                               atol=1e-6 * max(1.0, np.abs(want).max()))
    # and it is not the ideal actuator's controller
    ideal = lqg_controller(plant, "adm", plant.scenario.weights,
                           sample_plant(plant, plant.scenario.sensors, wk=False))
    assert np.abs(ideal.D - ref.D).max() > 0.01 * np.abs(ref.D).max()
    np.testing.assert_allclose(np.array(data["law"]["D"]), ref.D, rtol=1e-12, atol=1e-12)
    stored = measure(plant, "adm", plant.scenario.weights, controller="lqg").x90
    for v in ("xp1_acc", "f1", "x"):
        assert data["x90"][v] == pytest.approx(stored[v], rel=1e-12)


def test_a_bad_export_is_refused_with_its_entry_named(lqg_export, tmp_path) -> None:
    data = lqg_export[1]
    bad = dict(data)
    bad["law"] = {**data["law"], "A0": data["law"]["A0"][:-1]}
    (tmp_path / "a.json").write_text(json.dumps(bad))
    with pytest.raises(ParameterError, match=r"a\.json: law\.A0 must be a finite"):
        load_controller(tmp_path / "a.json")
    (tmp_path / "b.json").write_text(json.dumps({**data, "format": "other"}))
    with pytest.raises(ParameterError, match="not a halfcar-tune controller export"):
        load_controller(tmp_path / "b.json")
    with pytest.raises(ParameterError, match="cannot read"):
        load_controller(tmp_path / "missing.json")


def test_an_unstable_controller_is_named_and_its_word_length_measured(tmp_path) -> None:
    """A design whose controller is unstable on its own (a non-dominated trial of a
    paper-sensors run, seed 0: these weights) is exported with a warning: no balanced form,
    its spectral radius (checked against the JSON's matrices) and its float32 error in
    closed loop, which is far above 0.1 N."""
    w = ("x=8.41496,theta=25.4447,xp1=0.537746,xp2=0.00125836,xt1=0.0324409,xt2=0.0151685,"
         "xp1_acc=361.488,xp2_acc=486.376,f1=1.83366,f2=0.00407053")
    p = cli("controller", "--weights", w, "--no-fmu", "--out", str(tmp_path / "u"))
    assert p.returncode == 0, p.stderr
    assert "warning: the controller on its own is unstable" in p.stderr
    data = json.loads((tmp_path / "u" / "controller.json").read_text())
    prec = data["precision"]
    A = load_controller(tmp_path / "u" / "controller.json").linear()[0]
    radius = float(np.abs(np.linalg.eigvals(A)).max())
    assert radius > 1.0 and prec["controller_spectral_radius"] == pytest.approx(radius)
    assert not prec["controller_stable"] and data["law"]["realisation"] == "design"
    assert max(prec["closed_loop_float32_error_N"]) > 0.1


def test_the_exported_loop_gives_the_projects_disk_margin(lqg_export) -> None:
    """Issue 28's margin, checked on the exported matrices: the loop at the actuator inputs
    formed from python-control's frequency responses of the exported controller and plant,
    ``L = -K(z) P(z)``, has at the margin's dips the balanced disk margin the robustness
    measures report (1e-9), and nowhere on a 400-point grid a smaller one."""
    from halfcar_tune import control_systems
    from halfcar_tune.compute.margins import _balanced_inverse_mu
    from halfcar_tune.compute.robustness import lqg_robustness
    from halfcar_tune.study.problem.objectives import lqg_controller, sampled_plant

    out = lqg_export[0]
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    m = lqg_robustness(sp, lqg_controller(plant, "adm", plant.scenario.weights, sp))
    cs = control_systems(sp, _law(out))
    P = cs.plant[[f"y_{n}" for n in sp.meas.names], ["f1_cmd", "f2_cmd"]]
    T = sp.sample_time

    def alpha(f):
        z = np.exp(2j * np.pi * np.asarray(f) * T)
        L = np.stack([-(cs.controller(zz) @ P(zz)) for zz in z])
        return _balanced_inverse_mu(L)

    assert alpha(m.disk_margin.dips).min() == pytest.approx(m.disk_margin.alpha, rel=1e-9)
    grid = np.geomspace(0.05, 0.49 / T, 400)
    assert alpha(grid).min() >= m.disk_margin.alpha * (1 - 1e-9)
