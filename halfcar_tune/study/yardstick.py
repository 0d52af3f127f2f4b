"""The convex yardstick as a service: cross-checks of designs and the cached comfort bound.

The bound is computed once per scenario and kept in ``studies/bound-cache.json`` under a
fingerprint of everything it depends on (vehicle, calibrated road, limits, Pade order), so
the run summary and the report can quote the search's best comfort as a ratio to it without
importing cvxpy. ``halfcar-tune run`` computes a missing bound in a separate process while it
searches.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from halfcar_tune.compute.evaluate import Plant, make_design, prepare
from halfcar_tune.model.scenario import Scenario, Weights
from halfcar_tune.study.direct import DirectGain

__all__ = [
    "bound_json",
    "cached_bound",
    "cached_direct",
    "crosscheck_designs",
    "direct_certificate",
    "fingerprint",
    "start_bound",
]

CACHE = Path(os.environ.get("HALFCAR_BOUND_CACHE", "studies/bound-cache.json"))
"""The bound cache, relative to the working directory (``HALFCAR_BOUND_CACHE`` moves it; the
tests use a temporary file)."""


def fingerprint(plant: Plant) -> str:
    """A digest of what the bound depends on."""
    s = plant.scenario
    payload = json.dumps({"vehicle": asdict(s.vehicle), "road": asdict(s.road),
                          "limits": asdict(s.limits), "delay_states": plant.aug.blocks[
                              "delay"].stop - plant.aug.blocks["delay"].start},
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def _read_cache(path: Path = CACHE) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def cached_bound(plant: Plant, path: Path = CACHE) -> dict[str, Any] | None:
    """The cached bound of this scenario, or None."""
    return _read_cache(path).get(fingerprint(plant))


def bound_json(plant: Plant, *, use_cache: bool = True, path: Path = CACHE) -> dict[str, Any]:
    """The bound as plain data (computed, or read from the cache), and cache it."""
    if use_cache:
        hit = cached_bound(plant, path)
        if hit is not None:
            return hit
    from halfcar_tune.compute.lmi import BOUND_TOLERANCE, comfort_bound

    r = comfort_bound(plant)
    out = {
        "scenario": r.scenario,
        "status": r.status,
        "feasible": r.feasible,
        "comfort": None if math.isnan(r.comfort) else r.comfort,
        "x90": r.x90,
        "achieved_comfort": None if math.isnan(r.achieved_comfort) else r.achieved_comfort,
        "tolerance": BOUND_TOLERANCE,
        "relax": {k: (None if math.isnan(v) else v) for k, v in r.relax.items()},
    }
    _write_cache(fingerprint(plant), out, path)
    return out


def _write_cache(key: str, value: dict[str, Any], path: Path) -> None:
    try:  # write atomically; a concurrent writer at worst recomputes
        cache = _read_cache(path)
        cache[key] = value
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(cache, indent=1))
        tmp.replace(path)
    except OSError:
        pass


def _direct_key(plant: Plant, method: str, comfort: str) -> str:
    return f"{fingerprint(plant)}:direct:{method}:{comfort}"


def cached_direct(plant: Plant, method: str = "adm", comfort: str = "raw", path: Path = CACHE
                  ) -> DirectGain | None:
    """The cached direct-gain optimum of this scenario, or None."""
    hit = _read_cache(path).get(_direct_key(plant, method, comfort))
    try:
        return DirectGain.from_dict(hit) if isinstance(hit, dict) else None
    except (KeyError, TypeError):
        return None


def direct_certificate(plant: Plant, starts: list[Weights], *, method: str = "adm",
                       comfort: str = "raw", path: Path = CACHE) -> DirectGain:
    """Optimise the gain from ``starts``; the cache keeps the best result found so far."""
    from halfcar_tune.study.direct import direct_gain

    r = direct_gain(plant, starts, method=method, comfort=comfort)
    old = cached_direct(plant, method, comfort, path)
    if old is not None and old.status == "feasible" and not (
            r.status == "feasible" and r.comfort < old.comfort):
        return old
    _write_cache(_direct_key(plant, method, comfort), r.to_dict(), path)
    return r


_BOUND_MAIN = ("import sys; sys.path.insert(0, sys.argv.pop(1)); "
               "from halfcar_tune.cli import main; raise SystemExit(main())")
"""The bound process's programme: the package this process runs, from where it was imported."""


def start_bound(scenario: Scenario) -> subprocess.Popen[bytes] | None:
    """Start computing a missing bound in another process (None if cached or unavailable).

    The process runs in isolated mode (``python -I``: no current folder, user site or
    ``PYTHON*`` variables on its path) and imports halfcar-tune from the folder this process
    imported it from, so a ``halfcar_tune/`` folder in the working directory is never run.
    """
    plant = prepare(scenario)
    if os.environ.get("HALFCAR_NO_BOUND") or cached_bound(plant) is not None:
        return None
    target = str(Path(scenario.source).resolve()) if scenario.source else scenario.name
    package_root = str(Path(__file__).resolve().parents[2])
    try:
        return subprocess.Popen([sys.executable, "-I", "-c", _BOUND_MAIN, package_root, "bound",
                                 "--scenario", target, "--json"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


def crosscheck_designs(plant: Plant, method: str, designs: dict[str, Weights]
                       ) -> list[dict[str, Any]]:
    """H2-SDP against Riccati for each named weight set."""
    from halfcar_tune.compute.lmi import h2_crosscheck

    out = []
    for name, w in designs.items():
        r = h2_crosscheck(plant, make_design(plant, method, w))
        out.append({"name": name, "status": r.status, "gain_rel_diff": r.gain_rel_diff,
                    "cost_rel_diff": r.cost_rel_diff})
    return out
