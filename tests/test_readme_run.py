"""The README's sample output of the main job is what `make run` prints, within the tolerances
docs/setup.md states for figures that may differ between machines.

The run is the README's (``halfcar-tune run --trials 200``, seed 0, the front verified in time
domain), in an empty folder; only the LMI bound is left out (``HALFCAR_NO_BOUND``, as every
run of the suite), so the ladder lines are not compared here (test_lmi checks the bound).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.helpers import ROOT, cli

pytestmark = pytest.mark.slow

README = (ROOT / "README.md").read_text(encoding="utf-8")

# docs/setup.md, "Figures that may differ between machines" (measured: the same locked
# versions with OpenBLAS's most generic kernels against its Haswell ones)
OBJECTIVE_ATOL = 0.001  # a table entry (printed to 3 decimals): one unit of the last digit
HV_ATOL = 0.0005  # the hypervolume, printed to 4 decimals
COUNT_ATOL = 5  # feasible, refined, verified and passing designs
EVALUATIONS_RTOL = 0.06  # design evaluations of the refinement
# the best comfort design is the gain refinement's, a local optimum among many: measured with
# the same code and versions, 0.1716 on one machine and 0.17107 on another (an AMD EPYC),
# its other columns moved by up to 0.004
GAIN_COMFORT_ATOL = 0.002
GAIN_COLUMNS_ATOL = 0.01
BEST_COMFORT_TARGET = 0.166
# the rows compared: which columns of each (the best handling and best force designs may be
# other trials, near ties that other rounding orders the other way, so only their objective)
COMPARED = {"Table 5 ADM": slice(None), "best comfort": slice(None),
            "best handling": slice(1, 2), "best force": slice(2, 3)}
ATOL = {"best comfort": (GAIN_COMFORT_ATOL, GAIN_COLUMNS_ATOL)}
"""Per row, the tolerance of its first column and of the others (OBJECTIVE_ATOL elsewhere)."""


@dataclass(frozen=True)
class MainJob:
    """The figures of one printing of the main job."""

    rows: dict[str, tuple[int | None, tuple[float, ...]]]
    hypervolume: float
    verified: int
    passed: int
    feasible: int
    refined: int
    evaluations: int


def parse(text: str) -> MainJob:
    rows: dict[str, tuple[int | None, tuple[float, ...]]] = {}
    for m in re.finditer(r"^(Table 5 ADM|best comfort|best handling|best force) +(\d+)? +"
                         r"((?:\d+\.\d{3} *)+)$", text, flags=re.M):
        trial = int(m[2]) if m[2] else None
        rows[m[1]] = (trial, tuple(float(v) for v in m[3].split()))
    hv = re.search(r"^hypervolume of the feasible front (\d\.\d{4})", text, flags=re.M)
    ver = re.search(r"(\d+) front designs this run, (\d+) pass", text)
    counts = re.search(r"^200 complete \((\d+) feasible; (\d+) refined, (\d+) design "
                       r"evaluations in all\), 0 failed$", text, flags=re.M)
    assert hv and ver and counts and len(rows) == 4, text
    return MainJob(rows=rows, hypervolume=float(hv[1]), verified=int(ver[1]),
                   passed=int(ver[2]), feasible=int(counts[1]), refined=int(counts[2]),
                   evaluations=int(counts[3]))


def _readme_main_job() -> str:
    start = README.index("A real run from a fresh clone (seed 0;")
    return README[start:README.index("How to read it:", start)]


def test_the_readme_sample_parses() -> None:
    job = parse(_readme_main_job())
    assert job.rows["Table 5 ADM"][0] is None
    assert job.passed <= job.verified


def test_the_readme_main_job_is_what_a_run_prints(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items()  # the run as a user's: verified, and
           if k not in ("HALFCAR_NO_VERIFY", "HALFCAR_QUICK_GAIN")}  # the whole gain search
    done = cli("run", "--trials", "200", cwd=tmp_path, env=env, timeout=1200)
    assert done.returncode == 0, done.stderr[-2000:]
    readme, run = parse(_readme_main_job()), parse(done.stdout)
    for name, columns in COMPARED.items():
        (trial, values), (got_trial, got) = readme.rows[name], run.rows[name]
        if columns == slice(None):  # not a near tie: the same trial, every column
            assert got_trial == trial, (name, got_trial, trial)
        first, rest = ATOL.get(name, (OBJECTIVE_ATOL, OBJECTIVE_ATOL))
        g, v = got[columns], values[columns]
        assert g[0] == pytest.approx(v[0], abs=first), name
        assert g[1:] == pytest.approx(v[1:], abs=rest), name
    assert run.hypervolume == pytest.approx(readme.hypervolume, abs=HV_ATOL)
    for field in ("verified", "passed", "feasible", "refined"):
        assert abs(getattr(run, field) - getattr(readme, field)) <= COUNT_ATOL, field
    assert run.evaluations == pytest.approx(readme.evaluations, rel=EVALUATIONS_RTOL)
    # the target of the search under paper's limits (its disk margin 0.67 among them): the
    # best design that passes at most 0.166 (0.1718 with one gain start and one round)
    assert run.rows["best comfort"][1][0] <= BEST_COMFORT_TARGET
