"""Issue 30, an adversarial review of the export: hostile names, extreme options, stale files,
the float FMU's long steps, and the reads that could swallow a machine. Each case was shown
failing on the export's first commit (c7081f2) by the review, with the command the test runs."""

from __future__ import annotations

import json
import re
import resource
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune import load_controller
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.errors import OutputError, ParameterError
from halfcar_tune.output.controller import write_controller
from tests.helpers import cli

pytestmark = pytest.mark.xdist_group("controller_export")

GCC = shutil.which("gcc")
SCENARIO = Path(__file__).parents[2] / "halfcar_tune" / "scenarios" / "paper-sensors.toml"


def _named(tmp_path: Path, name: str) -> Path:
    text = re.sub(r"(?m)^name = .*$", lambda m: "name = " + json.dumps(name),
                  SCENARIO.read_text(), count=1)
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


@pytest.mark.skipif(GCC is None, reason="gcc is not on PATH")
@pytest.mark.parametrize("name", ["a---b", "a\u0001b", "a??/\nb", "x */ int y; /*", "<&\">"])
def test_a_hostile_scenario_name_is_data_in_every_file(tmp_path, name) -> None:
    """The header compiles with -Werror -pedantic (no trigraph, no closed comment), the
    FMU's model description is XML that fmpy reads, and the JSON keeps the name."""
    fmpy = pytest.importorskip("fmpy")
    out = tmp_path / "o"
    p = cli("controller", "--scenario", str(_named(tmp_path, name)), "--out", str(out))
    assert p.returncode == 0, p.stderr
    (tmp_path / "t.c").write_text(f'#include "{out / "controller.h"}"\n'
                                  "void f(lqg_state *s, const double *y, double *u);\n"
                                  "void f(lqg_state *s, const double *y, double *u) "
                                  "{ lqg_step(s, y, u); }\n")
    r = subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c",
                        "-o", str(tmp_path / "t.o"), str(tmp_path / "t.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with zipfile.ZipFile(out / "controller.fmu") as z:
        ET.fromstring(z.read("modelDescription.xml"))
    md = fmpy.read_model_description(str(out / "controller.fmu"))
    assert md.buildConfigurations[0].sourceFileSets[0].sourceFiles == ["fmu.c"]
    assert json.loads((out / "controller.json").read_text())["scenario"] == name


@pytest.mark.parametrize("args", [["--sample-rate", "1e-6"], ["--sample-rate", "0.01"],
                                  ["--sample-rate", "9.9"], ["--seed", "-1"], ["--out", ""]])
def test_extreme_options_are_one_line_and_exit_2(tmp_path, args) -> None:
    """--sample-rate 1e-6 hung for minutes, 0.01 raised a LinAlgError traceback, --seed -1
    a ValueError traceback; --out "" wrote into the working folder."""
    cmd = ["controller", "--scenario", "paper", "--no-fmu", *args]
    if "--out" not in args:
        cmd += ["--out", str(tmp_path / "x")]
    p = cli(*cmd, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert sorted(q.name for q in tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def export():
    from tests.output.test_controller_atomic import table5_export

    return table5_export()


def test_a_failed_write_removes_every_folder_it_made(tmp_path, export) -> None:
    out = tmp_path / "n1" / "n2" / "n3"
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, hard))
    try:
        with pytest.raises(OutputError):
            write_controller(out, export, fmu=False)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(GCC is None, reason="gcc is not on PATH")
def test_an_earlier_fmu_does_not_stay_beside_another_design(tmp_path, export) -> None:
    out = tmp_path / "d"
    write_controller(out, export, fmu=True)
    assert (out / "controller.fmu").exists()
    files = write_controller(out, export, fmu=False)
    assert files.removed == ("controller.fmu",)
    assert not (out / "controller.fmu").exists()


@pytest.mark.skipif(GCC is None, reason="gcc is not on PATH")
def test_the_float_fmu_takes_a_step_of_25_samples(tmp_path) -> None:
    """The float32 FMU compared the step with the float sample time 0.00200000009 s: a
    step of 25 samples (0.05 s) was refused. It simulates now, as the double one does."""
    fmpy = pytest.importorskip("fmpy")
    out = tmp_path / "f"
    p = cli("controller", "--precision", "float32", "--out", str(out))
    assert p.returncode == 0, p.stderr
    res = fmpy.simulate_fmu(str(out / "controller.fmu"), stop_time=1.0, step_size=0.05,
                            output_interval=0.05, output=["u.f1"])
    assert res["time"][-1] == pytest.approx(1.0) and np.all(res["u.f1"] == 0.0)


def test_an_infeasible_design_is_exported_with_a_warning(tmp_path) -> None:
    """Table 5's weights on paper-sensors break its disk-margin limit (alpha 0.62 < 0.67):
    exported as asked, with a warning and the limits it breaks in controller.json."""
    p = cli("controller", "--no-fmu", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    assert "warning: this design breaks limits" in p.stderr and "disk_margin" in p.stderr
    design = json.loads((tmp_path / "o" / "controller.json").read_text())["design"]
    assert design["feasible"] is False and "disk_margin" in design["violated"]


def test_a_state_feedback_has_no_hankel_values(tmp_path) -> None:
    p = cli("controller", "--scenario", "paper", "--delay-samples", "1", "--no-fmu", "--out",
            str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    law = json.loads((tmp_path / "o" / "controller.json").read_text())["law"]
    assert law["states"] == 0 and law["hankel_singular_values"] == []
    assert law["realisation"] == "static"


def test_the_closed_loop_keeps_its_signal_names() -> None:
    from halfcar_tune import control_systems
    from halfcar_tune.compute.controller_law import law_of
    from halfcar_tune.study.problem.objectives import lqg_controller, sampled_plant

    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    ctrl = lqg_controller(plant, "adm", plant.scenario.weights, sp)
    cl = control_systems(sp, law_of(ctrl, (500.0, 500.0))).closed_loop
    assert cl.input_labels[0] == "w0" and cl.input_labels[-1] == "v_pitch_rate"
    assert cl.output_labels[-2:] == ["f1_cmd", "f2_cmd"] and "xp1_acc" in cl.output_labels


@pytest.mark.parametrize("reader", ["weights", "controller"])
def test_a_read_of_a_device_or_a_huge_file_is_refused(tmp_path, reader) -> None:
    """``--weights-file /dev/zero`` was killed at 24 GB of memory: a file read back is a
    regular file of at most 16 MiB."""
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(17 * 1024 * 1024)
    for path, word in (("/dev/zero", "not a regular file"), (str(big), "larger than")):
        if reader == "weights":
            p = cli("controller", "--scenario", "paper", "--weights-file", path, "--no-fmu",
                    "--out", str(tmp_path / "o"))
            assert p.returncode == 2 and word in p.stderr, p.stderr
        else:
            with pytest.raises(ParameterError, match=word):
                load_controller(path)


def test_load_controller_is_strict_about_types(tmp_path) -> None:
    out = tmp_path / "o"
    assert cli("controller", "--scenario", "paper", "--no-fmu", "--out", str(out)
               ).returncode == 0
    data = json.loads((out / "controller.json").read_text())
    for key, bad, word in (("delay_samples", True, "whole numbers"),
                           ("sample_time", "0.002", "sample_time")):
        (tmp_path / "b.json").write_text(json.dumps({**data, key: bad}))
        with pytest.raises(ParameterError, match=word):
            load_controller(tmp_path / "b.json")
