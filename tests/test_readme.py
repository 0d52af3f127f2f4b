"""The README's and the docs pages' numbers come from the code; every page is reachable."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import halfcar_tune
from halfcar_tune.cli import main
from halfcar_tune.study.tables.baseline import PAPER_TABLE4

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PAGES = {p.name: p.read_text() for p in sorted((ROOT / "docs").glob("*.md"))}
DOCS = "\n".join([README, *PAGES.values()])
"""The README and every page of docs/, the text the examples below are taken from."""


def test_the_readme_is_short_and_links_every_docs_page() -> None:
    assert len(README.splitlines()) <= 220
    for name in PAGES:
        assert f"(docs/{name})" in README, name
    for heading in ("## Limitations", "## Running the tests", "make run", "make test",
                    '-m "not slow"'):
        assert heading in README, heading


def test_links_between_pages_resolve() -> None:
    for name, text in {"README.md": README, **{f"docs/{n}": t for n, t in PAGES.items()}}.items():
        base = (ROOT / name).parent
        for target in re.findall(r"\]\(([^)#]+\.md)\)", text):
            assert (base / target).resolve().is_file(), (name, target)


def test_baseline_table_matches_the_code() -> None:
    block = DOCS.split("<!-- baseline:paper -->")[1].split("<!-- /baseline:paper -->")[0]
    rows = [r for r in block.strip().splitlines()[2:]]
    ours = {m: halfcar_tune.evaluate(method=m) for m in ("passive", "cm", "adm")}
    assert len(rows) == 10
    for r in rows:
        cells = [c.strip() for c in r.strip("|").split("|")]
        v = cells[0]
        for m, cell in zip(("passive", "cm", "adm"), cells[1:4], strict=True):
            assert cell == f"{ours[m][v]:.4g}", (v, m)
        for m, cell in zip(("passive", "cm", "adm"), cells[5:8], strict=True):
            assert cell == f"{PAPER_TABLE4[m][v]:.4g}", (v, m)


def test_evaluate_example_matches_the_cli(capsys: pytest.CaptureFixture[str]) -> None:
    block = DOCS.split("$ .venv/bin/halfcar-tune evaluate\n")[1].split("```")[0]
    assert main(["evaluate"]) == 0
    out = capsys.readouterr().out
    norm = [re.sub(r"\s+", " ", ln).strip() for ln in out.strip().splitlines()]
    assert norm == [re.sub(r"\s+", " ", ln).strip() for ln in block.strip().splitlines()]


def test_every_name_the_readme_uses_is_importable() -> None:
    names = set(re.findall(r"halfcar_tune\.([A-Za-z_]\w*)\(", DOCS))
    assert {"tune", "evaluate"} <= names
    for name in names:
        assert name in halfcar_tune.__all__, name
        assert callable(getattr(halfcar_tune, name)), name


def test_robust_evaluate_example_matches_the_cli(capsys: pytest.CaptureFixture[str]) -> None:
    head = "$ .venv/bin/halfcar-tune evaluate --scenario paper-robust --weights "
    weights, block = DOCS.split(head)[1].split("```")[0].split("\n", 1)
    assert main(["evaluate", "--scenario", "paper-robust", "--weights", weights]) == 0
    out = capsys.readouterr().out
    norm = [re.sub(r"\s+", " ", ln).strip() for ln in out.strip().splitlines()]
    assert norm == [re.sub(r"\s+", " ", ln).strip() for ln in block.strip().splitlines()]
