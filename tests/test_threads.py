"""One BLAS thread per process unless the user chose otherwise (see halfcar_tune/__init__)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.helpers import ROOT

_PROBE = ("import halfcar_tune, os, numpy; "
          "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])")


@pytest.mark.parametrize(("given", "expected"), [(None, "1 1"), ("2", "2 1")])
def test_blas_threads(given: str | None, expected: str) -> None:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = str(ROOT)
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                         env=env, check=True, cwd=ROOT)
    assert out.stdout.split() == expected.split()
