"""Issue 26 item 13: ``export`` says how many rows of ``pareto.csv`` are not verified in time
domain. Failed on 0fb6274: it printed the two paths only."""

from __future__ import annotations

import pandas as pd

from halfcar_tune.cli.app import main
from halfcar_tune.study.engine.search import tune
from tests.helpers import paper_text_without_buildable


def test_export_counts_the_unverified_rows(tmp_path, capsys) -> None:
    path = tmp_path / "nb.toml"
    path.write_text(paper_text_without_buildable())
    url = f"sqlite:///{tmp_path / 's.db'}"
    tune(trials=12, scenario=str(path), refine=False, verify=False, storage=url,
         study_name="s")
    rc = main(["export", "--study-name", "s", "--storage", url, "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert rc == 0
    pareto = pd.read_csv(tmp_path / "o" / "pareto.csv", keep_default_na=False)
    n = len(pareto)
    assert n > 0 and (pareto["verified"] == "").sum() == n
    assert f"{n} of {n} rows of pareto.csv are not verified in time domain" in out
