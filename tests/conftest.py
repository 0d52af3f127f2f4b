from __future__ import annotations

import os
import tempfile
from typing import Any

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import Plant, prepare

# the bound cache goes to a temporary file, one per test process: a pytest-xdist worker
# inherits the path made by the main process (marked in _HALFCAR_TEST_CACHE) and makes its
# own, as some tests write the session's cache whole; a HALFCAR_BOUND_CACHE the user set is
# kept. Runs do not start bound computations.
if os.environ.get("HALFCAR_BOUND_CACHE", "") in ("", os.environ.get("_HALFCAR_TEST_CACHE")):
    _cache = os.path.join(tempfile.mkdtemp(), "bound.json")
    os.environ["HALFCAR_BOUND_CACHE"] = os.environ["_HALFCAR_TEST_CACHE"] = _cache
os.environ.setdefault("HALFCAR_NO_BOUND", "1")
# runs do not verify their front in time domain (and say so): the tests of the verification
# remove it with monkeypatch.delenv (docs/verification.md)
os.environ.setdefault("HALFCAR_NO_VERIFY", "1")
# runs refine the gain quickly (one task, one round, no random starts; and say so): the tests
# of the gain refinement remove it (halfcar_tune.study.engine.gain_refine.QUICK_GAIN_ENV)
os.environ.setdefault("HALFCAR_QUICK_GAIN", "1")


@pytest.fixture(scope="session")
def plant() -> Plant:
    """The default scenario, calibrated."""
    return prepare("paper")


@pytest.fixture(scope="session")
def paper_bound(plant: Plant) -> Any:
    """The LMI comfort bound of the default scenario (``lmi.comfort_bound``, an SDP of some
    10 s), solved once for the session: a frozen result, read it."""
    from halfcar_tune.compute import lmi

    return lmi.comfort_bound(plant)


def random_weights(rng: np.random.Generator) -> dict[str, float]:
    """Table 5 names, log-uniform in the search box [1e-3, 1e3]."""
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    return {k: float(10 ** rng.uniform(-3, 3)) for k in TABLE3_VARIABLES}
