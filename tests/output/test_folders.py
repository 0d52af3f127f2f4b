"""Default report folders stay inside ``reports/`` whatever the study name."""

from __future__ import annotations

from pathlib import Path

import pytest

from halfcar_tune.output.folders import report_folder, safe_folder_name


@pytest.mark.parametrize("name", ["paper-adm-pareto", "a.b_c-1", "Run2"])
def test_plain_names_are_kept(name: str) -> None:
    assert safe_folder_name(name) == name
    assert report_folder(name) == Path("reports") / name


@pytest.mark.parametrize("name", ["../../escaped", "/etc/x", "..", ".", "a/b", "x\n![i](/e)",
                                  "", ".hidden", "C:\\win", "名前"])
def test_other_names_map_to_one_folder_inside(name: str) -> None:
    folder = safe_folder_name(name)
    assert folder and "/" not in folder and "\\" not in folder and "\n" not in folder
    assert not folder.startswith(".")
    assert (Path("reports") / folder).resolve().parent == Path("reports").resolve()


def test_long_names_fit_a_file_system() -> None:
    long = "B" * 300
    folder = safe_folder_name(long)
    assert len(folder) <= 100 and folder.startswith("B" * 80)
    assert safe_folder_name("B" * 301) != folder
    assert safe_folder_name("B" * 100) == "B" * 100


def test_different_names_never_share_a_folder() -> None:
    names = ["a/b", "a_b", "a b", "a\\b", "../a_b"]
    assert len({safe_folder_name(n) for n in names}) == len(names)


def test_explicit_out_wins() -> None:
    assert report_folder("../x", "/tmp/here") == Path("/tmp/here")
