"""The cached certificates a run is measured against: the LMI comfort bound and the
direct-gain optimum, nominal and per operating condition (the H2 cross-checks of designs are
:mod:`halfcar_tune.study.yardsticks.crosscheck`).

Longer than 600 lines because the nominal and the per-condition certificates share one cache
file, its reader and writer, and the checks every cached number passes before it is printed
(tests patch them on this module); the bound processes and the wait for them belong here too.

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
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.evaluate import Plant, prepare
from halfcar_tune.compute.lmi_result import BOUND_TOLERANCE, BoundResult
from halfcar_tune.errors import SolverError, StudyError
from halfcar_tune.model.scenario import Scenario, Weights
from halfcar_tune.study.problem.design_spec import DesignSpec
from halfcar_tune.study.tables.results import best_feasible_designs, best_feasible_weights
from halfcar_tune.study.yardsticks.direct import DirectGain

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "CHECK_TOLERANCE",
    "MAX_CACHE_BYTES",
    "CheckedBound",
    "CheckedDirect",
    "ConditionBound",
    "RobustBound",
    "bound_json",
    "bound_problem",
    "bound_result",
    "cached_bound",
    "cached_direct",
    "cached_direct_robust",
    "cached_robust_bound",
    "check_cache",
    "checked_bound",
    "checked_direct",
    "computed_at",
    "direct_after_run",
    "direct_certificate",
    "direct_certificate_robust",
    "direct_problem",
    "fingerprint",
    "read_cache",
    "robust_bound",
    "robust_direct_after_run",
    "start_bound",
    "start_robust_bound",
    "wait_for_robust_bounds",
]

CACHE = Path(os.environ.get("HALFCAR_BOUND_CACHE", "studies/bound-cache.json"))
"""The bound cache, relative to the working directory (``HALFCAR_BOUND_CACHE`` moves it; the
tests use a temporary file)."""


def scenario_caps(scenario: Scenario) -> dict[str, float]:
    """The x90 caps [SI units] beyond Table 3 that the LMI bound holds for ``scenario``: its
    buildability limits' travel and tyre caps and, with a saturation rule, the force x90 at
    which the actuator saturates with the rule's probability. These are the search's limits
    that are convex in the bound's programme (a variance cap); the others (least damping,
    steady force after the step, noise force, the ``[robustness]`` limits) are not, and the
    bound relaxes them."""
    from halfcar_tune.study.problem.objectives import saturation_x90

    b = scenario.buildable
    caps = {v: float(limit) for v, limit in b.response_limits}
    if b.saturation_probability is not None:
        fmax = scenario.actuator.force_limits(scenario.limits.f1, scenario.limits.f2)
        for v, f in zip(("f1", "f2"), fmax, strict=True):
            caps[v] = min(caps.get(v, math.inf),
                          saturation_x90(f, b.saturation_probability))
    return caps


def relaxed_by_bound(scenario: Scenario) -> tuple[str, ...]:
    """The search's limits the LMI bound does not hold on ``scenario`` (see
    :func:`scenario_caps`)."""
    b = scenario.buildable
    out = [k for k in ("min_damping", "step_height", "noise_force") if getattr(b, k) is not None]
    if scenario.robustness.any:
        out.append("[robustness]")
    return tuple(out)


def bound_holds(scenario: Scenario) -> str:
    """``the Table 3 limits and the x90 caps (...); it relaxes ...``: the limits of the search
    the LMI bound of ``scenario`` holds and those it relaxes."""
    caps = list(scenario_caps(scenario))
    if scenario.buildable.saturation_probability is not None:
        caps = [c for c in caps if c not in ("f1", "f2")] + ["saturation"]
    held = "the Table 3 limits" + (f" and the x90 caps ({', '.join(caps)})" if caps else "")
    relaxed = relaxed_by_bound(scenario)
    return held + (f"; it relaxes {', '.join(relaxed)}, which are not convex in its "
                   "programme" if relaxed else "")


def bound_limits_note(scenario: Scenario) -> str:
    """``(the bound holds ...)``: :func:`bound_holds` as a parenthesis."""
    return f"(the bound holds {bound_holds(scenario)})"


def fingerprint(plant: Plant) -> str:
    """A digest of what the bound depends on."""
    s = plant.scenario
    payload = json.dumps({"vehicle": asdict(s.vehicle), "road": asdict(s.road),
                          "limits": asdict(s.limits), "delay_states": plant.aug.blocks[
                              "delay"].stop - plant.aug.blocks["delay"].start},
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


MAX_CACHE_BYTES = 16 << 20
"""The largest bound cache read [B] (16 MiB; an entry is a few kB): a larger file is refused
unread (a 300 MB one was read whole, 8.6 s and 780 MB of memory)."""


def read_cache(path: Path = CACHE) -> dict[str, Any]:
    """The bound cache's entries: ``{}`` when it is missing, unreadable or not a JSON object
    (its entries are then computed again and the file rewritten).

    Opened without blocking and checked on the open file, so a FIFO or a device in its place
    cannot hang the command, whatever replaced the file since.

    Raises
    ------
    StudyError
        The path is not a regular file (a FIFO, a folder, a device), or holds more than
        :data:`MAX_CACHE_BYTES`: the user's mistake, said on one line, nothing written.
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except IsADirectoryError:
        raise StudyError(f"bound cache {path}: not a regular file; HALFCAR_BOUND_CACHE names "
                         "the cache, a JSON file") from None
    except OSError:
        return {}
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise StudyError(f"bound cache {path}: not a regular file; HALFCAR_BOUND_CACHE "
                             "names the cache, a JSON file")
        if st.st_size > MAX_CACHE_BYTES:
            raise StudyError(f"bound cache {path}: {st.st_size} bytes, more than a bound cache "
                             f"may hold ({MAX_CACHE_BYTES} bytes); not read")
        try:
            raw = f.read(MAX_CACHE_BYTES + 1)
        except OSError:
            return {}
    if len(raw) > MAX_CACHE_BYTES:  # grew since its size was read
        raise StudyError(f"bound cache {path}: more than a bound cache may hold "
                         f"({MAX_CACHE_BYTES} bytes); not read")
    try:
        data = json.loads(raw)
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}


_read_cache = read_cache


def check_cache(path: Path = CACHE) -> None:
    """Refuse a bound cache that :func:`read_cache` refuses, before a command's heavy work
    (``run`` checks it before its search, not after)."""
    read_cache(path)


def bound_key(plant: Plant, caps: bool = False) -> str:
    """The cache key of the scenario's bound: under the Table 3 limits, or (``caps``) with
    the x90 caps of :func:`scenario_caps` as well."""
    if not caps:
        return fingerprint(plant)
    text = json.dumps(scenario_caps(plant.scenario), sort_keys=True)
    return f"{fingerprint(plant)}:caps:{hashlib.sha256(text.encode()).hexdigest()[:16]}"


def cached_bound(plant: Plant, path: Path = CACHE, *, caps: bool = False
                 ) -> BoundResult | None:
    """The cached bound of this scenario as stored (with ``caps``: the bound that holds the
    x90 caps too), unchecked, or None (also for an entry that does not read as a bound).
    Print only what :func:`checked_bound` returns."""
    hit = _read_cache(path).get(bound_key(plant, caps))
    try:
        return BoundResult.from_dict(hit) if hit is not None else None
    except ValueError:
        return None


def computed_at(plant: Plant, path: Path = CACHE, *, key: str | None = None) -> str:
    """When the cache entry of this scenario's bound (or of ``key``) was computed, as
    ``YYYY-MM-DDTHH:MM:SS+00:00``, or ``at an unknown time`` (an entry written before the
    time was kept)."""
    hit = _read_cache(path).get(key or fingerprint(plant))
    when = hit.get("computed_at") if isinstance(hit, dict) else None
    return when if isinstance(when, str) and len(when) <= 40 else "at an unknown time"


CHECK_TOLERANCE = 1e-6
"""Largest relative difference between a cached comfort and its gain re-evaluated [-] (the
re-evaluation is the same computation; the difference is rounding)."""
REEVALUATION_TOLERANCE = 1e-5
"""The same for a bound's gain, re-evaluated on the augmented system instead of the bound
model (they agree to 1e-6)."""
ACHIEVED_GAP = 1e-3
"""Largest relative excess of the bound's gain's comfort over the bound itself."""


def _bound_gain_x90(plant: Plant, K: NDArray[np.float64]) -> dict[str, float] | None:
    """x90 of every variable under ``u = K z`` over ``[plant, road, delay]`` (Lyapunov on the
    evaluation's augmented system), or None if the gain has the wrong shape or does not
    stabilise it."""
    import scipy.linalg as sla

    from halfcar_tune.compute.augmented import VARIABLES
    from halfcar_tune.compute.evaluate import LAMBDA90

    aug = plant.aug
    b = aug.blocks
    idx = np.r_[b["plant"], b["inputs"]]
    if K.shape != (2, len(idx)):
        return None
    Acl = aug.A.copy()
    Acl[:, idx] += aug.B @ K
    if not np.max(np.linalg.eigvals(Acl).real) < 0:
        return None
    rows = list(aug.force_rows)
    C = aug.C.copy()
    C[rows] = 0.0
    C[np.ix_(rows, idx)] = K
    _, (t, _) = sla.matrix_balance(Acl, permute=False, separate=True)
    try:
        Xs = sla.solve_continuous_lyapunov(Acl / t[:, None] * t[None, :],
                                           -aug.W * np.outer(aug.E / t, aug.E / t))
    except (np.linalg.LinAlgError, ValueError):
        return None
    Cs = C * t[None, :]
    var = np.einsum("ij,jk,ik->i", Cs, Xs, Cs)
    if not np.isfinite(var).all():
        return None
    return dict(zip(VARIABLES, map(float, LAMBDA90 * np.sqrt(np.maximum(var, 0.0))),
                    strict=True))


def bound_problem(plant: Plant, b: BoundResult, best_design: float = math.nan, *,
                  caps: bool = False) -> str:
    """Why a cached bound must not be printed (empty if it passes its check).

    A feasible bound's gain is re-evaluated with the Lyapunov equation on the augmented
    system: it must stabilise it, meet every limit but the accelerations (and with ``caps``
    every x90 cap of :func:`scenario_caps`), reach the comfort
    the entry records (to :data:`REEVALUATION_TOLERANCE`) and that comfort must lie within
    ``[bound (1 - BOUND_TOLERANCE), bound (1 + ACHIEVED_GAP)]``. Against the study's best
    feasible comfort ``best_design`` [-] (NaN: none): the bound may not exceed it (beyond
    :data:`BOUND_TOLERANCE`), nor be infeasible.
    """
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    has_design = math.isfinite(best_design)
    if not b.feasible:
        return (f"it says no linear feedback meets the limits, but the study has feasible "
                f"designs (best comfort {best_design:.5g})" if has_design else "")
    if b.augmented_gain is None:
        return "it holds no gain to re-evaluate (written by an earlier version)"
    x90 = _bound_gain_x90(plant, b.augmented_gain)
    if x90 is None:
        return "its gain does not stabilise the closed loop"
    lim = plant.scenario.limits.as_dict()
    extra = scenario_caps(plant.scenario) if caps else {}
    held = {**lim, **{v: min(c, lim.get(v, math.inf)) for v, c in extra.items()}}
    over = [v for v in (*TABLE3_VARIABLES, *(c for c in held if c not in TABLE3_VARIABLES))
            if v not in ("xp1_acc", "xp2_acc") and not x90[v] <= held[v] * (1 + CHECK_TOLERANCE)]
    if over:
        return f"its gain, re-evaluated, breaks the {', '.join(over)} limit"
    achieved = max(x90["xp1_acc"] / lim["xp1_acc"], x90["xp2_acc"] / lim["xp2_acc"])
    if not abs(achieved - b.achieved_comfort) <= REEVALUATION_TOLERANCE * achieved:
        return (f"its gain, re-evaluated, reaches comfort {achieved:.5g}, not the "
                f"{b.achieved_comfort:.5g} the entry records")
    tol = min(max(BOUND_TOLERANCE, b.tolerance), ACHIEVED_GAP)  # its stated accuracy, capped
    if not achieved * (1 - ACHIEVED_GAP) <= b.comfort <= achieved * (1 + tol):
        return (f"its value {b.comfort:.5g} does not match its own gain's comfort "
                f"{achieved:.5g}")
    if has_design and best_design < b.comfort * (1 - BOUND_TOLERANCE):
        return (f"it is above the study's best feasible design {best_design:.5g}, which no "
                "lower bound can be")
    return ""


@dataclass(frozen=True)
class CheckedBound:
    """A bound fit to print, and what was done to make sure of it."""

    result: BoundResult | None
    """The bound (None: none is cached, or the cached one failed and was not recomputed)."""
    notes: tuple[str, ...]
    """One line each: where the bound came from, what was checked, what failed."""


def _compute_bound(plant: Plant, path: Path, caps: bool = False) -> BoundResult:
    from halfcar_tune.compute.lmi import comfort_bound

    r = comfort_bound(plant, scenario_caps(plant.scenario)) if caps else comfort_bound(plant)
    _write_cache(bound_key(plant, caps), r.to_dict(), path)
    return r


def checked_bound(plant: Plant, best_design: float = math.nan, *, recompute: bool = True,
                  use_cache: bool = True, compute_missing: bool = False, path: Path = CACHE,
                  solved_by_this_run: bool = False, caps: bool = False) -> CheckedBound:
    """The cached bound after :func:`bound_problem`; one that fails is recomputed (with
    ``recompute``) and the notes say so.

    Parameters
    ----------
    best_design : float
        The study's best feasible comfort [-] (NaN: no study, or no feasible design).
    compute_missing : bool
        Compute the bound when the cache has none (else the result is None).
    solved_by_this_run : bool
        The entry was written by this run's own bound process (``run`` started it because
        the cache had none): the note says so instead of "from the cache".
    caps : bool
        The bound that holds the scenario's x90 caps as well (:func:`scenario_caps`), not
        the Table 3 limits alone.

    Notes
    -----
    Re-evaluating a cached gain shows that the comfort it records is *reached*, not that
    none lower is: a gain of any design, padded with zeros, makes an entry that passes every
    re-evaluation. That the value is a lower bound rests on the SDP solve that wrote the
    entry (its dual is not kept), and the note says so rather than calling the bound
    checked; ``halfcar-tune bound --no-cache`` solves it again.

    Raises
    ------
    SolverError
        Only when a bound missing from the cache (``compute_missing``) cannot be computed.
    """
    hit = cached_bound(plant, path, caps=caps) if use_cache else None
    if hit is None:
        if not compute_missing:
            return CheckedBound(None, ())
        return CheckedBound(_compute_bound(plant, path, caps), ())
    when = computed_at(plant, path, key=bound_key(plant, caps))
    reason = bound_problem(plant, hit, best_design, caps=caps)
    name = "LMI bound with the x90 caps" if caps else "LMI bound"
    if not reason:
        source = (f"{name} solved by this run (in a second process during its search, "
                  f"written {when})" if solved_by_this_run
                  else f"{name} from the cache (computed {when})")
        if hit.feasible:
            what = (f"its gain, re-evaluated with the Lyapunov equation, reaches "
                    f"{hit.achieved_comfort:.5g} and meets every limit, so that comfort is "
                    "reachable; that none lower is (that it is a bound) rests on the SDP "
                    "solve that wrote it and is not re-checked here (halfcar-tune bound "
                    "--no-cache solves it again)")
        else:
            what = ("infeasible, and no feasible design contradicts it (that none exists "
                    "rests on the SDP solve that wrote it)")
        return CheckedBound(hit, (f"{source}: {what}",))
    value = f"{hit.comfort:.5g}" if hit.feasible else "infeasible"
    note = f"the cached {name} ({value}, computed {when}) failed its check: {reason}"
    if not recompute:
        return CheckedBound(None, (f"{note}; not used (halfcar-tune bound --no-cache "
                                   "recomputes it)",))
    try:
        fresh = _compute_bound(plant, path, caps)
    except SolverError as exc:
        return CheckedBound(None, (f"{note}; recomputing it failed: {exc}",))
    value = f"{fresh.comfort:.5g}" if fresh.feasible else "infeasible"
    again = bound_problem(plant, fresh, best_design, caps=caps)
    notes = [f"{note}; recomputed: {value}"]
    if again:
        notes.append(f"the recomputed {name} contradicts the study too: {again}")
    return CheckedBound(fresh, tuple(notes))


def bound_result(plant: Plant, *, use_cache: bool = True, path: Path = CACHE) -> BoundResult:
    """The bound (read from the cache and checked, or computed and cached)."""
    c = checked_bound(plant, use_cache=use_cache, compute_missing=True, path=path)
    if c.result is None:  # the cached entry failed its check, and recomputing it failed
        raise SolverError("; ".join(c.notes))
    return c.result


def bound_json(plant: Plant, *, use_cache: bool = True, path: Path = CACHE) -> dict[str, Any]:
    """The bound as plain data, :meth:`BoundResult.to_dict` of :func:`bound_result`."""
    return bound_result(plant, use_cache=use_cache, path=path).to_dict()


def _write_cache(key: str, value: dict[str, Any], path: Path) -> None:
    """Write ``value`` (with the time it was computed, ``computed_at``) under ``key``."""
    from datetime import UTC, datetime

    value = {**value, "computed_at": datetime.now(UTC).isoformat(timespec="seconds")}
    try:  # write atomically; a concurrent writer at worst recomputes
        cache = _read_cache(path)
        cache[key] = value
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(cache, indent=1))
        tmp.replace(path)
    except OSError:
        pass


DIRECT_PROBLEM = "all-limits"
"""The nominal direct-gain rung's problem in its cache key: every limit of the search (an
entry written under the x90 caps and a stability margin alone, before, is not read)."""


def _direct_key(plant: Plant, method: str, comfort: str) -> str:
    """The direct rung's cache key: the bound's fingerprint and the search's other limits
    (buildability, robustness, the actuator), which the rung holds too."""
    s = plant.scenario
    limits = json.dumps({"buildable": asdict(s.buildable), "robustness": asdict(s.robustness),
                         "actuator": asdict(s.actuator)}, sort_keys=True, default=str)
    digest = hashlib.sha256(limits.encode()).hexdigest()[:12]
    return f"{fingerprint(plant)}:direct:{DIRECT_PROBLEM}-{digest}:{method}:{comfort}"


def _cached_direct_at(key: str, path: Path) -> DirectGain | None:
    """The direct-gain entry under ``key``, unchecked, or None (also for one that does not
    read as a DirectGain, which is then recomputed and overwritten)."""
    hit = _read_cache(path).get(key)
    try:
        return DirectGain.from_dict(hit) if hit is not None else None
    except ValueError:
        return None


def direct_problem(plant: Plant, d: DirectGain, comfort: str = "raw", *, robust: bool = False,
                   bound: float = math.nan, best_design: float = math.nan) -> str:
    """Why a cached direct-gain optimum must not be printed (empty if it passes).

    Its gain is re-evaluated (:func:`~halfcar_tune.study.yardsticks.direct.measure_gain`, or on
    every condition with ``robust``): stable with the margin, every limit met, its comfort the
    entry's to :data:`CHECK_TOLERANCE`; the comfort may not lie below the LMI bound ``bound``
    [-] (NaN: none). An infeasible entry fails when the study has a feasible design
    (``best_design`` [-] finite), which as a start makes it feasible.
    """
    from halfcar_tune.study.yardsticks.direct import measure_gain, measure_gain_robust

    if d.status != "feasible":
        return (f"it says no feasible gain exists, but the study has feasible designs (best "
                f"comfort {best_design:.5g})" if math.isfinite(best_design) else "")
    K = np.array(d.gain, dtype=float)
    n = plant.aug.n_plant
    if K.shape != (2, n) or not np.isfinite(K).all():
        return f"its gain is not a finite 2 x {n} matrix"
    if robust:
        from halfcar_tune.compute.robust import prepare_robust

        m = measure_gain_robust(prepare_robust(plant), K, comfort)
    else:
        m = measure_gain(plant, K, comfort)
    if m is None:
        return "its gain, re-evaluated, does not stabilise the car"
    bad = [k for k, v in m.constraints.items() if v > 0]
    if bad:
        return f"its gain, re-evaluated, breaks {', '.join(bad)}"
    if not abs(m.comfort - d.comfort) <= CHECK_TOLERANCE * m.comfort:
        return (f"its gain, re-evaluated, reaches comfort {m.comfort:.5g}, not the "
                f"{d.comfort:.5g} the entry records")
    if math.isfinite(bound) and d.comfort < bound * (1 - BOUND_TOLERANCE):
        which = "the largest per-condition LMI bound" if robust else "the LMI bound"
        return f"it is below {which} {bound:.5g}, which no linear feedback can be"
    return ""


@dataclass(frozen=True)
class CheckedDirect:
    """A direct-gain optimum fit to print, and what was done to make sure of it."""

    result: DirectGain | None
    """The optimum (None: none cached and none computed)."""
    from_cache: bool
    """The result is the cache's entry (checked), not this call's solve."""
    notes: tuple[str, ...]
    """One line each: where it came from, what was checked, what failed."""


def checked_direct(plant: Plant, starts: Sequence[DesignSpec], *, method: str = "adm",
                   comfort: str = "raw", robust: bool = False, solve: str = "if-needed",
                   best_design: float = math.nan, bound: float = math.nan,
                   path: Path = CACHE) -> CheckedDirect:
    """The direct-gain optimum, every cached number checked (:func:`direct_problem`).

    ``solve``: ``always`` solves from the scenario's Table 5 weights and ``starts`` and keeps
    the better of that and a cached entry that passes; ``if-needed`` solves only when the
    entry is missing, fails its check, or is beaten by ``best_design`` (the study's best
    feasible comfort [-], whose designs ``starts`` are: a direct solve from them can only be
    better); ``if-failed`` as ``if-needed`` but a missing entry stays missing.
    """
    from halfcar_tune.study.yardsticks.direct import direct_gain, direct_gain_robust

    key = (_robust_direct_key(plant, method, comfort) if robust
           else _direct_key(plant, method, comfort))
    hit = _cached_direct_at(key, path)
    when = computed_at(plant, path, key=key)
    note = ""
    if hit is not None:
        reason = direct_problem(plant, hit, comfort, robust=robust, bound=bound,
                                best_design=best_design)
        beaten = (not reason and hit.status == "feasible" and bool(starts)
                  and best_design < hit.comfort * (1 - CHECK_TOLERANCE))
        what = "robust direct-gain" if robust else "direct-gain"
        on = " on every condition" if robust else ""
        holds = ("is stable with the margin, meets every limit" if robust
                 else "meets every limit of the search")
        checked = (f"{what} optimum from the cache (computed {when}), checked: its gain, "
                   f"re-evaluated{on}, {holds} and "
                   f"reaches {hit.comfort:.5g}" if hit.status == "feasible" else
                   f"{what} search from the cache (computed {when}): no feasible gain")
        if reason:
            value = f"{hit.comfort:.5g}" if hit.status == "feasible" else "infeasible"
            note = (f"the cached {what} optimum ({value}, computed {when}) failed its "
                    f"check: {reason}; recomputed")
            hit = None
        elif beaten:
            note = (f"the study's best design {best_design:.5g} beats the cached direct-gain "
                    f"optimum {hit.comfort:.5g} (computed {when}): re-solved from the study's "
                    "best designs")
        elif solve != "always":
            return CheckedDirect(hit, True, (checked,))
    elif solve == "if-failed":
        return CheckedDirect(None, False, ())
    all_starts: list[DesignSpec] = [plant.scenario.weights, *starts]
    r = (direct_gain_robust(plant, [w for w in all_starts if isinstance(w, Weights)],
                            method=method, comfort=comfort) if robust
         else direct_gain(plant, all_starts, method=method, comfort=comfort))
    value = f"{r.comfort:.5g}" if r.status == "feasible" else "no feasible gain"
    if hit is not None and hit.status == "feasible" and not (
            r.status == "feasible" and r.comfort < hit.comfort):
        return CheckedDirect(hit, True, (*((note,) if note else ()), checked,
                                         f"(this solve, from {r.starts} starts, reached "
                                         f"{value}; the cache's is kept)"))
    _write_cache(key, r.to_dict(), path)
    return CheckedDirect(r, False, (f"{note}: {value}",) if note else ())


def cached_direct(plant: Plant, method: str = "adm", comfort: str = "raw", path: Path = CACHE
                  ) -> DirectGain | None:
    """The cached direct-gain optimum of this scenario as stored, unchecked, or None."""
    return _cached_direct_at(_direct_key(plant, method, comfort), path)


def direct_after_run(plant: Plant, trials: pd.DataFrame, *, method: str = "adm",
                     comfort: str = "raw", bound: float = math.nan, path: Path = CACHE
                     ) -> CheckedDirect:
    """The direct-gain optimum for a run's ladder: the cache's entry if it passes its check
    and the run's best feasible design does not beat it, else solved from the run's three
    best feasible designs (a missing entry is computed once per scenario;
    ``HALFCAR_NO_BOUND`` skips that, as it skips the bound)."""
    feas = trials[trials["feasible"]]
    best = float(feas["comfort"].min()) if not feas.empty else math.nan
    solve = "if-failed" if os.environ.get("HALFCAR_NO_BOUND") else "if-needed"
    return checked_direct(plant, best_feasible_designs(trials, 3), method=method,
                          comfort=comfort, solve=solve, best_design=best, bound=bound,
                          path=path)


def robust_direct_after_run(plant: Plant, trials: pd.DataFrame, *, method: str = "adm",
                            comfort: str = "raw", bound: float = math.nan, path: Path = CACHE
                            ) -> CheckedDirect:
    """The robust direct-gain optimum for a robust run's ladder or report, checked as
    :func:`direct_after_run` checks the nominal one: the cache's entry, re-evaluated on every
    condition (stable with the margin, every limit met, its worst-case comfort reproduced to
    :data:`CHECK_TOLERANCE`, not below ``bound``, the largest per-condition LMI bound [-],
    NaN: none), is used if it passes and the run's best feasible design does not beat it;
    else it is solved again from the run's three best feasible designs, and the notes say
    so. A missing entry stays missing (about 20 s a start on every condition:
    ``halfcar-tune direct --from-study`` computes it)."""
    feas = trials[trials["feasible"]]
    best = float(feas["comfort"].min()) if not feas.empty else math.nan
    return checked_direct(plant, best_feasible_weights(trials, 3), method=method,
                          comfort=comfort, robust=True, solve="if-failed", best_design=best,
                          bound=bound, path=path)


def direct_certificate(plant: Plant, starts: list[Weights], *, method: str = "adm",
                       comfort: str = "raw", path: Path = CACHE) -> DirectGain:
    """Optimise the gain from ``starts`` (Table 5's weights first); the cache keeps the best
    result found so far that passes its check."""
    r = checked_direct(plant, [w for w in starts if w != plant.scenario.weights],
                       method=method, comfort=comfort, solve="always", path=path).result
    assert r is not None
    return r


_BOUND_MAIN = ("import sys; sys.path.insert(0, sys.argv.pop(1)); "
               "from halfcar_tune.cli import main; raise SystemExit(main())")
"""The bound process's programme: the package this process runs, from where it was imported."""


def start_bound(scenario: Scenario) -> subprocess.Popen[bytes] | None:
    """Start computing a missing bound (the Table 3 one, or the one with the x90 caps where
    the scenario has caps: ``halfcar-tune bound`` computes both) in another process (None
    if cached or unavailable).

    The process runs in isolated mode (``python -I``: no current folder, user site or
    ``PYTHON*`` variables on its path) and imports halfcar-tune from the folder this process
    imported it from, so a ``halfcar_tune/`` folder in the working directory is never run.
    """
    plant = prepare(scenario)
    if os.environ.get("HALFCAR_NO_BOUND"):
        return None
    hit = cached_bound(plant)
    missing = hit is None or bool(bound_problem(plant, hit))
    if not missing and scenario_caps(scenario):  # the bound on the search's convex limits
        capped = cached_bound(plant, caps=True)
        missing = missing or capped is None or bool(bound_problem(plant, capped, caps=True))
    return _start_bound_process(scenario) if missing else None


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


def _passing_bound(plant: Plant, path: Path) -> BoundResult | None:
    """The cached bound if it passes :func:`bound_problem` (alone, without a study), else
    None."""
    hit = cached_bound(plant, path)
    return hit if hit is not None and not bound_problem(plant, hit) else None


def cached_robust_bound(plant: Plant, path: Path = CACHE) -> RobustBound:
    """The per-condition bounds of a robust scenario that the cache holds and that pass
    their check (the others ``not computed``)."""
    names, plants = _robust_plants(plant)
    return RobustBound(tuple(_condition_bound(n, _passing_bound(p, path))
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


BOUND_WAIT = 300.0
"""How long a run waits for the bound process after its search [s]."""
WAIT_POLL = 2.0
"""How often the wait looks at the cache [s] (it re-reads it only when the file changed)."""
WAIT_HEARTBEAT = 60.0
"""After this long without a new bound [s], the wait says it is still waiting."""


def _mtime(path: Path) -> int | None:
    """The cache file's modification time [ns] (None if it does not exist)."""
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return None


def wait_for_robust_bounds(plant: Plant, proc: Any, *, say: Callable[[str], None],
                           timeout: float = BOUND_WAIT, poll: float = WAIT_POLL,
                           path: Path = CACHE, clock: Callable[[], float] = time.monotonic,
                           sleep: Callable[[float], None] = time.sleep) -> RobustBound:
    """Wait for the process computing the per-condition bounds of a robust scenario
    (:func:`start_robust_bound`), saying each bound as it lands in the cache.

    Parameters
    ----------
    plant : Plant
        The nominal plant of the robust scenario.
    proc : subprocess.Popen
        The bound process (``poll``, ``kill``, ``wait``).
    say : callable
        Receives one line at a time: how many were computed during the search, then
        ``bound k of n: <condition> <comfort or infeasible> (<t> s)`` per bound that lands
        (``t`` the time since the wait began [s]), ``still waiting ...`` after each
        :data:`WAIT_HEARTBEAT` s without one, and a last line if the process is stopped at
        ``timeout`` [s] or ends with a non-zero status before every bound is in.
    poll : float
        Seconds between looks at the cache.

    Returns
    -------
    RobustBound
        The bounds in the cache at the end (checked, as :func:`cached_robust_bound`).
    """
    start = clock()
    rb = cached_robust_bound(plant, path)
    n = len(rb.bounds)
    seen = {b.condition for b in rb.bounds if b.feasible is not None}
    if proc.poll() is None:  # (a process that already ended is only checked for failure)
        say(f"waiting for the per-condition LMI bounds: {len(seen)} of {n} computed during "
            f"the search (at most {timeout:g} s more)")
    stamp = _mtime(path)
    quiet_since = start
    while True:
        status = proc.poll()
        now_stamp = _mtime(path)
        if now_stamp != stamp or status is not None:
            stamp = now_stamp
            rb = cached_robust_bound(plant, path)
            for b in rb.bounds:
                if b.feasible is not None and b.condition not in seen:
                    seen.add(b.condition)
                    value = f"{b.comfort:.4g}" if b.feasible else "infeasible"
                    quiet_since = clock()
                    say(f"bound {len(seen)} of {n}: {b.condition} {value} "
                        f"({quiet_since - start:.1f} s)")
        if status is not None:
            if status != 0 and len(seen) < n:
                say(f"the bound computation ended with status {status}: {len(seen)} of {n} "
                    f"conditions computed (halfcar-tune bound --scenario "
                    f"{plant.scenario.name} says why)")
            return rb
        now = clock()
        if now - start >= timeout:
            proc.kill()
            proc.wait()
            say(f"stopped the bound computation after {timeout:g} s: {len(seen)} of {n} "
                "conditions computed")
            return cached_robust_bound(plant, path)
        if now - quiet_since >= WAIT_HEARTBEAT:
            say(f"still waiting for the bounds: {len(seen)} of {n} computed "
                f"({now - start:.0f} s)")
            quiet_since = now
        sleep(poll)


def _start_bound_process(scenario: Scenario) -> subprocess.Popen[bytes] | None:
    """``halfcar-tune bound`` of ``scenario`` in an isolated process (None if it cannot
    start), importing the package from the folder that holds this one's ``halfcar_tune``."""
    target = str(Path(scenario.source).resolve()) if scenario.source else scenario.name
    package_root = str(Path(__file__).resolve().parents[3])  # .../halfcar_tune/study/yardsticks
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
    """Optimise one gain on every condition from ``starts``; the cache keeps the best that
    passes its check."""
    r = checked_direct(plant, [w for w in starts if w != plant.scenario.weights],
                       method=method, comfort=comfort, robust=True, solve="always",
                       path=path).result
    assert r is not None
    return r
