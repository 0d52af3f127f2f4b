"""Issue 26 item 11: ``controller --out DIR`` writes its files atomically, as one set, never
through a symbolic link, says when it replaces an existing set, and refuses a dangling
``--out`` with a clear line. Each test failed on 0fb6274 (then with a pair of files; the set
is five since issue 30)."""

from __future__ import annotations

import json
import os
import resource
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.compute.lqg import lqg_design
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.compute.sampled import sample_plant
from halfcar_tune.errors import OutputError
from halfcar_tune.output.controller import NAMES, write_controller
from halfcar_tune.output.export import build_export
from tests.helpers import cli


def table5_export():
    """Table 5's LQG design on paper-sensors, built for export."""
    plant = prepare("paper-sensors")
    sp = sample_plant(plant, plant.scenario.sensors, wk=False)
    ctrl = lqg_design(sp, make_design(plant, "adm"))
    ev = evaluate_lqg(sp, ctrl)
    return build_export(plant, sp, ctrl, kind="lqg", design={"method": "adm"}, source=None,
                        x90=ev.x90, spectral_radius=ev.spectral_radius,
                        rng=np.random.default_rng(0))


@pytest.fixture(scope="module")
def design():
    return table5_export()


def _write(folder: Path, design, fmu: bool = False):
    return write_controller(folder, design, fmu=fmu)


def _no_temporaries(folder: Path) -> None:
    assert sorted(p.name for p in folder.iterdir() if p.name not in NAMES) == []


def test_a_linked_json_is_refused_and_its_target_untouched(tmp_path, design) -> None:
    outside = tmp_path / "precious.txt"
    outside.write_text("keep me\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "controller.json").symlink_to(outside)
    with pytest.raises(OutputError, match=r"controller\.json is a symbolic link"):
        _write(out, design)
    assert outside.read_text() == "keep me\n"
    assert (out / "controller.json").is_symlink()
    assert not (out / "controller.h").exists()
    _no_temporaries(out)


def test_an_unwritable_header_leaves_the_old_pair(tmp_path, design) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "controller.json").write_text("old json\n")
    (out / "controller.h").mkdir()  # cannot be replaced by a file
    with pytest.raises(OutputError, match=r"controller\.h"):
        _write(out, design)
    assert (out / "controller.json").read_text() == "old json\n"
    assert (out / "controller.h").is_dir()
    assert sorted(p.name for p in out.iterdir()) == ["controller.h", "controller.json"]
    _no_temporaries(out)


def test_a_write_cut_short_leaves_the_old_pair(tmp_path, design) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "controller.json").write_text("old json\n")
    (out / "controller.h").write_text("old header\n")
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, hard))
    try:
        with pytest.raises(OutputError, match=r"cannot write the controller"):
            _write(out, design)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert (out / "controller.json").read_text() == "old json\n"
    assert (out / "controller.h").read_text() == "old header\n"
    _no_temporaries(out)


def test_the_set_is_written_and_a_replacement_is_reported(tmp_path, design) -> None:
    out = tmp_path / "out"
    first = _write(out, design, fmu=True)
    assert first.replaced == ()
    assert {p.name for p in first.written} == set(NAMES)
    data = json.loads(first.json.read_text())
    assert data["delay_samples"] == 1
    assert "lqg_step" in (out / "controller.h").read_text()
    again = _write(out, design, fmu=True)
    assert set(again.replaced) == set(NAMES)
    assert json.loads(again.json.read_text()) == data
    _no_temporaries(out)


def test_the_files_follow_the_umask(tmp_path, design) -> None:
    """The files are readable by the team the umask lets read them (0644 under 022), not
    only by their writer (the temporary file's 0600; failed before issue 30's set)."""
    old = os.umask(0o022)
    try:
        files = _write(tmp_path / "out", design)
    finally:
        os.umask(old)
    for p in files.written:
        assert p.stat().st_mode & 0o777 == 0o644, p.name


def test_cli_dangling_out_and_replacement_lines(tmp_path) -> None:
    dangling = tmp_path / "gone"
    dangling.symlink_to(tmp_path / "nowhere")
    p = cli("controller", "--out", str(dangling))
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert "symbolic link" in p.stderr and "does not exist" in p.stderr
    assert "File exists" not in p.stderr
    assert not (tmp_path / "nowhere").exists()
    out = tmp_path / "c"
    assert cli("controller", "--out", str(out)).returncode == 0
    p = cli("controller", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "replaced the existing controller.h, controller_vectors.json" in p.stdout
    assert os.path.isfile(out / "controller.json")


def test_out_that_is_a_file_is_named(tmp_path, design) -> None:
    out = tmp_path / "f"
    out.write_text("x")
    with pytest.raises(OutputError, match=r"exists and is not a folder"):
        _write(out, design)
    assert out.read_text() == "x"


def test_a_failed_second_rename_puts_the_old_header_back(tmp_path, design, monkeypatch
                                                         ) -> None:
    from halfcar_tune.output import controller as mod

    out = tmp_path / "out"
    out.mkdir()
    (out / "controller.json").write_text("old json\n")
    (out / "controller.h").write_text("old header\n")
    real = os.replace

    def replace(src, dst):
        if Path(dst).name == "controller.json":
            raise PermissionError(13, "Permission denied")
        return real(src, dst)

    monkeypatch.setattr(mod.os, "replace", replace)
    with pytest.raises(OutputError, match=r"controller\.json: Permission denied"):
        _write(out, design)
    monkeypatch.undo()
    assert (out / "controller.json").read_text() == "old json\n"
    assert (out / "controller.h").read_text() == "old header\n"
    _no_temporaries(out)


def test_a_failed_write_leaves_no_new_folder(tmp_path, design) -> None:
    out = tmp_path / "new"
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, hard))
    try:
        with pytest.raises(OutputError):
            _write(out, design)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert not out.exists()
