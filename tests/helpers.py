"""Shared helpers of the tests: the CLI in a subprocess, trial counts, servers."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import optuna
import sqlalchemy

ROOT = Path(__file__).resolve().parents[1]


def cli(*args: str, cwd: Path | None = None, timeout: float = 600,
        **kw: Any) -> subprocess.CompletedProcess[str]:
    """``halfcar-tune ARGS`` in a new process (the checkout's package, whatever ``cwd``)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-m", "halfcar_tune.cli", *args],
                          capture_output=True, text=True, cwd=cwd or ROOT, timeout=timeout,
                          env=kw.pop("env", env), **kw)


def states(study: optuna.Study) -> dict[str, int]:
    """Trial counts by state name."""
    out: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        out[t.state.name] = out.get(t.state.name, 0) + 1
    return out


def wait_for_trials(db: Path, proc: subprocess.Popen[Any], timeout: float = 120.0,
                    count: int = 3) -> None:
    """Wait until a run has written ``count`` trials to the SQLite file ``db``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, "the run ended early"
        if db.exists():
            try:
                with sqlite3.connect(db, timeout=5) as c:
                    if c.execute("select count(*) from trials").fetchone()[0] >= count:
                        return
            except sqlite3.Error:
                pass
        time.sleep(0.05)
    raise AssertionError("the run wrote no trial in time")


def postgres_url() -> str | None:
    """The test server's URL, or None if it does not answer."""
    url = os.environ.get("HALFCAR_TEST_POSTGRES", "postgresql://postgres@127.0.0.1:5432/test")
    try:
        eng = sqlalchemy.create_engine(url, connect_args={"connect_timeout": 3})
        with eng.connect() as c:
            c.execute(sqlalchemy.text("select 1"))
        eng.dispose()
    except (ImportError, sqlalchemy.exc.SQLAlchemyError):  # psycopg missing, no server
        return None
    return url


def paper_text_without_buildable() -> str:
    """``paper.toml`` without its buildability and robustness limits (``[buildable]``,
    ``[robustness]`` and the travel and tyre keys of ``[limits]``): the problem the engine's
    mechanics tests were written on, where small searches find many feasible designs."""
    import re

    from halfcar_tune.model.scenario import load_scenario

    text = Path(load_scenario("paper").source).read_text()
    text = re.sub(r"\n\[buildable\][^\[]*", "\n", text)
    text = re.sub(r"\n\[robustness\][^\[]*", "\n", text)
    return re.sub(r"^(travel|tyre)[12] = .*\n", "", text, flags=re.M)


def paper_recommended_file(folder: Path) -> Path:
    """``paper.toml`` with the whole recommended ``[robustness]`` set (its relaxed passenger
    and offset limits on) as ``folder/rec.toml``, named ``paper-recommended``."""
    from halfcar_tune.model.scenario import load_scenario

    text = Path(load_scenario("paper").source).read_text()
    text = text.replace('name = "paper"', 'name = "paper-recommended"').replace(
        "max_time_constant = 4.0", "max_time_constant = 4.0\nload_travel_ratio = 1.0\n"
        "load_force = 450.0\noffset_force = 100.0", 1)
    path = folder / "rec.toml"
    path.write_text(text)
    return path


def paper_without_buildable() -> Any:
    """The ``paper`` scenario object without its buildability and robustness limits (see
    :func:`paper_text_without_buildable`)."""
    from dataclasses import replace

    from halfcar_tune.model.buildable import Buildable
    from halfcar_tune.model.robustness import Robustness
    from halfcar_tune.model.scenario import load_scenario

    return replace(load_scenario("paper"), buildable=Buildable(), robustness=Robustness())


@contextmanager
def restored_bound_cache() -> Iterator[Path]:
    """The session's bound cache file (a temporary one, see conftest), restored on exit to
    what it held (or removed if there was none)."""
    import halfcar_tune.study.yardsticks.yardstick as ys

    saved = ys.CACHE.read_text() if ys.CACHE.exists() else None
    try:
        yield ys.CACHE
    finally:
        if saved is None:
            ys.CACHE.unlink(missing_ok=True)
        else:
            ys.CACHE.write_text(saved)


def independent_disk_margin(sp: Any, ctrl: Any) -> Any:
    """``(alpha, P, K)``: ``alpha(f)``, the balanced multi-loop disk margin at the actuator
    inputs of the sampled controller ``ctrl`` on ``sp`` at ``f`` [Hz], by code the tool
    does not use: the frequency responses of the plant (with its applied-force memory) and
    of the controller each evaluated by python-control and multiplied, mu from slycot's
    AB13MD. ``P`` and ``K`` are python-control's systems of the plant (force in, sensors
    out) and of the controller. The caller imports ``control`` and ``slycot`` first
    (``pytest.importorskip``)."""
    import control
    import numpy as np
    import slycot

    T = sp.sample_time
    nz, ny = sp.Phi.shape[0], sp.Cy.shape[0]
    Ap = np.block([[sp.Phi, np.zeros((nz, 2))], [np.zeros((2, nz + 2))]])
    Bp = np.vstack([sp.Gam, np.eye(2)])
    P = control.ss(Ap, Bp, np.hstack([sp.Cy, sp.Dy]), np.zeros((ny, 2)), T)
    K = control.ss(ctrl.A, ctrl.B, ctrl.apply_row, np.zeros((2, ny)), T)

    def alpha(f: float) -> float:
        z = np.exp(2j * np.pi * f * T)
        L = -(K(z) @ P(z))
        M = np.linalg.inv(np.eye(2) + L) - 0.5 * np.eye(2)
        return float(1.0 / slycot.ab13md(M, np.array([1, 1]), np.array([2, 2]))[0])

    return alpha, P, K
