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
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from halfcar_tune.compute.evaluate import Plant, make_design, prepare
from halfcar_tune.compute.lmi_result import BoundResult
from halfcar_tune.errors import DesignError, SolverError
from halfcar_tune.model.scenario import Scenario, Weights
from halfcar_tune.study.direct import DirectGain
from halfcar_tune.study.results import best_feasible_weights, row_weights

if TYPE_CHECKING:
    import optuna
    import pandas as pd

__all__ = [
    "COST_TOLERANCE",
    "GAIN_TOLERANCE",
    "ConditionBound",
    "CrosscheckRow",
    "RobustBound",
    "bound_json",
    "bound_result",
    "cached_bound",
    "cached_direct",
    "cached_direct_robust",
    "cached_robust_bound",
    "crosscheck_design",
    "crosscheck_designs",
    "crosscheck_study",
    "direct_after_run",
    "direct_certificate",
    "direct_certificate_robust",
    "fingerprint",
    "robust_bound",
    "start_bound",
    "start_robust_bound",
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


def cached_bound(plant: Plant, path: Path = CACHE) -> BoundResult | None:
    """The cached bound of this scenario, or None (also for an entry that does not read as a
    bound, which is then recomputed and overwritten)."""
    hit = _read_cache(path).get(fingerprint(plant))
    try:
        return BoundResult.from_dict(hit) if hit is not None else None
    except ValueError:
        return None


def bound_result(plant: Plant, *, use_cache: bool = True, path: Path = CACHE) -> BoundResult:
    """The bound (read from the cache, or computed and cached)."""
    if use_cache:
        hit = cached_bound(plant, path)
        if hit is not None:
            return hit
    from halfcar_tune.compute.lmi import comfort_bound

    r = comfort_bound(plant)
    _write_cache(fingerprint(plant), r.to_dict(), path)
    return r


def bound_json(plant: Plant, *, use_cache: bool = True, path: Path = CACHE) -> dict[str, Any]:
    """The bound as plain data, :meth:`BoundResult.to_dict` of :func:`bound_result`."""
    return bound_result(plant, use_cache=use_cache, path=path).to_dict()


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


def _cached_direct_at(key: str, path: Path) -> DirectGain | None:
    """The direct-gain entry under ``key``, or None (also for one that does not read as a
    DirectGain, which is then recomputed and overwritten)."""
    hit = _read_cache(path).get(key)
    try:
        return DirectGain.from_dict(hit) if hit is not None else None
    except ValueError:
        return None


def _keep_best_direct(key: str, r: DirectGain, path: Path) -> DirectGain:
    """Cache ``r`` under ``key`` unless a better feasible result is cached; return the one
    kept."""
    old = _cached_direct_at(key, path)
    if old is not None and old.status == "feasible" and not (
            r.status == "feasible" and r.comfort < old.comfort):
        return old
    _write_cache(key, r.to_dict(), path)
    return r


def cached_direct(plant: Plant, method: str = "adm", comfort: str = "raw", path: Path = CACHE
                  ) -> DirectGain | None:
    """The cached direct-gain optimum of this scenario, or None."""
    return _cached_direct_at(_direct_key(plant, method, comfort), path)


def direct_after_run(plant: Plant, trials: pd.DataFrame, *, method: str = "adm",
                     comfort: str = "raw", path: Path = CACHE) -> DirectGain | None:
    """The cached direct-gain certificate, computed from the run's three best feasible
    designs when there is none yet (once per scenario; ``HALFCAR_NO_BOUND`` skips it, as it
    skips the bound)."""
    hit = cached_direct(plant, method, comfort, path)
    if hit is not None or os.environ.get("HALFCAR_NO_BOUND"):
        return hit
    return direct_certificate(plant, best_feasible_weights(trials, 3), method=method,
                              comfort=comfort, path=path)


def direct_certificate(plant: Plant, starts: list[Weights], *, method: str = "adm",
                       comfort: str = "raw", path: Path = CACHE) -> DirectGain:
    """Optimise the gain from ``starts``; the cache keeps the best result found so far."""
    from halfcar_tune.study.direct import direct_gain

    return _keep_best_direct(_direct_key(plant, method, comfort),
                             direct_gain(plant, starts, method=method, comfort=comfort), path)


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


GAIN_TOLERANCE = 1e-3
"""Largest relative difference ``||K_sdp - K||_F / ||K||_F`` of a passing cross-check."""
COST_TOLERANCE = 1e-5
"""Largest relative difference of the H2 cost from ``tr(Bw' P Bw)`` of a passing
cross-check."""


@dataclass(frozen=True)
class CrosscheckRow:
    """The cross-check of one design: the H2 SDP against its Riccati gain."""

    name: str
    """``trial N`` for a study's design, else ``Table 5 CM``/``Table 5 ADM``/``given
    weights``."""
    trial: int | None
    """The design's trial number in its study (None for a design not from a study)."""
    status: str
    """The SDP's status (``optimal``, ``infeasible``, ``optimal_inaccurate``, ...), or
    ``solver failed`` or ``no design`` when there was none."""
    gain_rel_diff: float
    """``||K_sdp - K_lqr||_F / ||K_lqr||_F`` [-]; NaN unless the SDP was solved."""
    cost_rel_diff: float
    """``|tr W - tr(Bw' P Bw)| / tr(Bw' P Bw)`` [-]; NaN unless the SDP was solved."""
    reason: str
    """Why the design did not pass (empty when it did)."""

    @property
    def passed(self) -> bool:
        """Solved to optimality, and gain and cost within :data:`GAIN_TOLERANCE` and
        :data:`COST_TOLERANCE`."""
        return not self.reason

    def as_json(self) -> dict[str, Any]:
        """The row as JSON-ready data (NaN as None), with ``passed``."""
        out: dict[str, Any] = {k: (None if isinstance(v, float) and math.isnan(v) else v)
                               for k, v in asdict(self).items()}
        out["passed"] = self.passed
        return out


def crosscheck_design(plant: Plant, method: str, weights: Weights, *, name: str,
                      trial: int | None = None) -> CrosscheckRow:
    """Cross-check one design; a design or solver failure becomes the row's status and
    reason (never an exception), so that a list of designs is checked whole."""
    from halfcar_tune.compute.lmi import h2_crosscheck

    nan = math.nan
    try:
        design = make_design(plant, method, weights)
    except DesignError as exc:
        return CrosscheckRow(name, trial, "no design", nan, nan, " ".join(str(exc).split()))
    try:
        r = h2_crosscheck(plant, design)
    except SolverError as exc:
        return CrosscheckRow(name, trial, "solver failed", nan, nan,
                             " ".join(str(exc).split()))
    if r.status != "optimal":
        reason = f"the SDP ended with status {r.status!r}"
    elif not r.gain_rel_diff <= GAIN_TOLERANCE:
        reason = f"gain differs by {r.gain_rel_diff:.3g} (tolerance {GAIN_TOLERANCE:g})"
    elif not r.cost_rel_diff <= COST_TOLERANCE:
        reason = f"cost differs by {r.cost_rel_diff:.3g} (tolerance {COST_TOLERANCE:g})"
    else:
        reason = ""
    return CrosscheckRow(name, trial, r.status, r.gain_rel_diff, r.cost_rel_diff, reason)


def crosscheck_designs(plant: Plant, method: str, designs: Mapping[str, Weights]
                       ) -> list[CrosscheckRow]:
    """H2-SDP against Riccati for each named weight set, one row each."""
    return [crosscheck_design(plant, method, w, name=name) for name, w in designs.items()]


def crosscheck_study(study: optuna.Study) -> tuple[str, list[CrosscheckRow]]:
    """The study's method and the cross-check of each design of its feasible Pareto front
    (in order of comfort), one row each, named ``trial N``."""
    from halfcar_tune.study.opening import study_scenario
    from halfcar_tune.study.results import pareto_frame, trials_frame

    method = str(study.user_attrs.get("method", "adm"))
    plant = prepare(study_scenario(study))
    front = pareto_frame(trials_frame(study))
    rows = []
    for _, r in front.iterrows():
        number = int(r["number"])
        w = row_weights(r)
        rows.append(crosscheck_design(plant, method, w, name=f"trial {number}", trial=number))
    return method, rows


# ----------------------------------------------------------------------------- robust yardstick
@dataclass(frozen=True)
class ConditionBound:
    """The LMI comfort bound of one operating condition (its own plant, the same limits)."""

    condition: str
    status: str
    """The solver's status, ``infeasible`` when no linear state feedback meets the limits on
    this condition, or ``not computed``."""
    feasible: bool | None
    """None when not computed."""
    comfort: float
    """The bound [-] (acceleration x90 / limit); NaN unless computed and feasible."""
    relax: Mapping[str, float | None]
    """On an infeasible condition: each single Table 3 limit whose removal makes it
    feasible, with the least value it would need [SI unit] (None: not computed)."""


@dataclass(frozen=True)
class RobustBound:
    """Per-condition LMI bounds of a robust scenario: the largest is a lower bound on the
    worst-case comfort of every design, since any gain meeting every limit on every
    condition has, on each condition ``c``, a comfort at least that condition's bound."""

    bounds: tuple[ConditionBound, ...]
    """One per condition, the nominal first."""

    @property
    def computed(self) -> int:
        """How many conditions have their bound computed."""
        return sum(b.feasible is not None for b in self.bounds)

    @property
    def infeasible(self) -> tuple[ConditionBound, ...]:
        """The conditions on which no linear state feedback meets every limit (then no
        design is feasible on the whole set)."""
        return tuple(b for b in self.bounds if b.feasible is False)

    @property
    def largest(self) -> ConditionBound | None:
        """The largest feasible bound computed (None if none is)."""
        done = [b for b in self.bounds if b.feasible]
        return max(done, key=lambda b: b.comfort) if done else None


def _condition_bound(name: str, b: BoundResult | None) -> ConditionBound:
    if b is None:
        return ConditionBound(name, "not computed", None, math.nan, {})
    return ConditionBound(name, b.status, b.feasible, b.comfort, dict(b.relax))


def _robust_plants(plant: Plant) -> tuple[tuple[str, ...], tuple[Plant, ...]]:
    from halfcar_tune.compute.robust import prepare_robust

    rp = prepare_robust(plant)
    return rp.names, rp.plants


def cached_robust_bound(plant: Plant, path: Path = CACHE) -> RobustBound:
    """The per-condition bounds of a robust scenario that the cache holds (the others
    ``not computed``)."""
    names, plants = _robust_plants(plant)
    return RobustBound(tuple(_condition_bound(n, cached_bound(p, path))
                             for n, p in zip(names, plants, strict=True)))


def robust_bound(plant: Plant, *, use_cache: bool = True, path: Path = CACHE) -> RobustBound:
    """Every condition's bound (computed where the cache lacks it, and cached one by one, so
    an interrupted computation keeps what it finished)."""
    names, plants = _robust_plants(plant)
    return RobustBound(tuple(_condition_bound(n, bound_result(p, use_cache=use_cache,
                                                              path=path))
                             for n, p in zip(names, plants, strict=True)))


def start_robust_bound(scenario: Scenario) -> subprocess.Popen[bytes] | None:
    """Start computing the missing per-condition bounds of a robust scenario in another
    process (``halfcar-tune bound`` on it); None if all are cached or unavailable."""
    plant = prepare(scenario)
    if os.environ.get("HALFCAR_NO_BOUND") or cached_robust_bound(plant).computed == len(
            _robust_plants(plant)[0]):
        return None
    return _start_bound_process(scenario)


def _start_bound_process(scenario: Scenario) -> subprocess.Popen[bytes] | None:
    target = str(Path(scenario.source).resolve()) if scenario.source else scenario.name
    package_root = str(Path(__file__).resolve().parents[2])
    try:
        return subprocess.Popen([sys.executable, "-I", "-c", _BOUND_MAIN, package_root, "bound",
                                 "--scenario", target, "--json"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


def _robust_direct_key(plant: Plant, method: str, comfort: str) -> str:
    _, plants = _robust_plants(plant)
    joint = hashlib.sha256(":".join(fingerprint(p) for p in plants).encode()).hexdigest()[:16]
    return f"{joint}:direct-robust:{method}:{comfort}"


def cached_direct_robust(plant: Plant, method: str = "adm", comfort: str = "raw",
                         path: Path = CACHE) -> DirectGain | None:
    """The cached direct-gain optimum over every condition of a robust scenario, or None."""
    return _cached_direct_at(_robust_direct_key(plant, method, comfort), path)


def direct_certificate_robust(plant: Plant, starts: list[Weights], *, method: str = "adm",
                              comfort: str = "raw", path: Path = CACHE) -> DirectGain:
    """Optimise one gain on every condition from ``starts``; the cache keeps the best."""
    from halfcar_tune.study.direct import direct_gain_robust

    return _keep_best_direct(_robust_direct_key(plant, method, comfort),
                             direct_gain_robust(plant, starts, method=method, comfort=comfort),
                             path)
