"""Section ``fixed`` (issue 28): the fixed-structure output-feedback reference on
``paper-sensors`` (:mod:`halfcar_tune.compute.fixed_structure`), its gains tuned for comfort
under every limit the search holds its LQG designs to, and measured.

``python -m bench fixed`` tunes from the stored gains (``tests/data/fixed_structure_gains.json``)
and from a few fixed starts, prints the tuned controller's comfort, every constraint's margin
and the wall time, then checks it on cars within the tolerances and in the time domain (the
front's verification); ``python -m bench.fixed_structure --save`` also writes the best gains
back.

The tuning: the 11 numbers of :class:`~halfcar_tune.compute.fixed_structure.
FixedStructureGains` in scaled coordinates (``c / 1000`` N s/m, ``k_t / 10^4`` N/m, ``f_w``
Hz, ``f_d / 10`` Hz), each start first by Nelder-Mead on a penalty (comfort plus 100 times
the squared constraint violations, an unstable loop 100 plus its spectral radius), then by
SLSQP on the epigraph form (minimise ``t`` with each seat's comfort part below ``t`` and
every constraint of :func:`~halfcar_tune.study.problem.objectives.measure_lqg_controller`
at most zero) with forward differences of the measures (one evaluation per coordinate).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

GAINS_FILE = Path(__file__).resolve().parents[1] / "tests" / "data" / "fixed_structure_gains.json"
"""The tuned gains (and the comfort and constraints they reached when tuned)."""

SCENARIO = "paper-sensors"
TARGET = 0.45
"""Issue 28's comfort for the reference."""

Array = NDArray[np.float64]

_SCALE = np.array([1e3, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3, 1e4, 1.0, 10.0])
_LOWER = np.array([-100, -100, -100, -100, -20, -20, -100, -100, 0.0, 0.05, 0.5])
_UPPER = np.array([150, 150, 100, 100, 40, 40, 100, 100, 4.0, 1.0, 20.0])
"""Bounds in scaled coordinates: the washout corner 0.05-1 Hz (the issue's 0.1-0.5 Hz
inside), the derivative corner 5-200 Hz, the travel stiffness 0-4e4 N/m, the damping gains
-1e5 to 1.5e5 N s/m."""
RESERVE = 1e-5
"""Every constraint of the stored gains is at most ``-RESERVE`` (a margin against rounding:
the optimum sits on several limits at once)."""


def to_vector(gains: Any) -> Array:
    """Scaled coordinates of a :class:`FixedStructureGains`."""
    v = [*gains.sky_body, *gains.sky_seat, *gains.rel_damping, *gains.pitch,
         gains.travel_stiffness, gains.washout, gains.derivative]
    return np.asarray(v, dtype=float) / _SCALE


def from_vector(x: Array) -> Any:
    """The :class:`FixedStructureGains` of scaled coordinates."""
    from halfcar_tune.compute.fixed_structure import FixedStructureGains

    v = np.asarray(x, dtype=float) * _SCALE
    return FixedStructureGains(sky_body=(float(v[0]), float(v[1])),
                               sky_seat=(float(v[2]), float(v[3])),
                               rel_damping=(float(v[4]), float(v[5])),
                               pitch=(float(v[6]), float(v[7])),
                               travel_stiffness=float(v[8]), washout=float(v[9]),
                               derivative=float(v[10]))


class Problem:
    """The measures of the scenario's fixed-structure controllers, cached by coordinates."""

    def __init__(self, scenario: str = SCENARIO, *, reserve: float = RESERVE,
                 washout: tuple[float, float] | None = None) -> None:
        from halfcar_tune.compute.evaluate import prepare
        from halfcar_tune.study.problem import objectives

        self.plant = prepare(scenario)
        self.sp = objectives.sampled_plant(self.plant)
        self.evaluations = 0
        self._cache: dict[bytes, Any] = {}
        self.names: tuple[str, ...] = ()
        self.best: tuple[float, Array] | None = None
        self.reserve = reserve
        self.lower, self.upper = _LOWER.copy(), _UPPER.copy()
        if washout is not None:
            self.lower[9], self.upper[9] = washout

    def controller(self, x: Array) -> Any:
        from halfcar_tune.compute.fixed_structure import fixed_structure_controller

        return fixed_structure_controller(self.sp, from_vector(x))

    def measure(self, x: Array) -> Any:
        """The TrialMeasures of ``x`` (None: an unstable loop, or no measures)."""
        from halfcar_tune.errors import HalfcarError
        from halfcar_tune.study.problem import objectives

        x = np.clip(np.asarray(x, dtype=float), self.lower, self.upper)
        key = x.tobytes()
        if key in self._cache:
            return self._cache[key]
        self.evaluations += 1
        try:
            with np.errstate(all="ignore"):
                m = objectives.measure_lqg_controller(self.plant, self.sp, self.controller(x))
        except (HalfcarError, np.linalg.LinAlgError, ValueError):
            m = None
        if m is not None and not self.names:
            self.names = tuple(m.constraints)
        if (m is not None and max(m.constraints.values()) <= -self.reserve
                and (self.best is None or m.comfort < self.best[0])):
            self.best = (float(m.comfort), x.copy())
        if len(self._cache) > 20000:
            self._cache.clear()
        self._cache[key] = m
        return m

    def penalty(self, x: Array) -> float:
        """Comfort plus 100 x the squared constraint violations (unstable: 100 + radius)."""
        xc = np.clip(x, self.lower, self.upper)
        out = float(np.sum((np.asarray(x) - xc) ** 2)) * 100.0
        m = self.measure(xc)
        if m is None:
            return out + 100.0 + self._radius(xc)
        viol = sum(max(0.0, float(c)) ** 2 for c in m.constraints.values())
        return out + float(m.comfort) + 100.0 * viol

    def _radius(self, x: Array) -> float:
        from halfcar_tune.compute.lqg_statistics import closed_loop

        try:
            return float(np.abs(np.linalg.eigvals(closed_loop(self.sp, self.controller(x))[0]))
                         .max())
        except (np.linalg.LinAlgError, ValueError):
            return 10.0

    def vector(self, x: Array) -> Array | None:
        """``[comfort parts..., constraints...]`` at ``x`` (None when it cannot be measured)."""
        m = self.measure(x)
        if m is None:
            return None
        return np.array([*m.parts["comfort"], *(float(m.constraints[k]) for k in self.names)])


def _slsqp(prob: Problem, x0: Array, *, iterations: int = 60, step: float = 1e-5
           ) -> Array:
    """SLSQP on the epigraph form from ``x0`` (feasible or not), forward differences."""
    from scipy.optimize import minimize

    prob.measure(x0)
    n = x0.size
    last: dict[str, Any] = {}

    def jac_all(x: Array) -> tuple[Array, Array]:
        key = x.tobytes()
        if last.get("key") == key:
            return last["f"], last["J"]
        f0 = prob.vector(x)
        if f0 is None:
            raise FloatingPointError("unmeasurable point")
        J = np.zeros((f0.size, n))
        for i in range(n):
            h = step * max(1.0, abs(x[i]))
            xi = x.copy()
            xi[i] += h
            fi = prob.vector(xi)
            if fi is None:
                xi[i] -= 2 * h
                fi = prob.vector(xi)
                if fi is None:
                    continue
                J[:, i] = (f0 - fi) / h
            else:
                J[:, i] = (fi - f0) / h
        last.update(key=key, f=f0, J=J)
        return f0, J

    def values(z: Array) -> Array:
        f = prob.vector(z[:n])
        if f is None:
            return np.full(len(prob.names) + 2, -1e3)  # unmeasurable: infeasible
        return np.concatenate([z[n] - f[:2], -f[2:] - prob.reserve])  # >= 0

    def jac(z: Array) -> Array:
        try:
            _, J = jac_all(np.ascontiguousarray(z[:n]))
        except FloatingPointError:
            return np.zeros((len(prob.names) + 2, n + 1))
        out = np.zeros((J.shape[0], n + 1))
        out[:2, n] = 1.0
        out[:, :n] = -J
        return out

    f0 = prob.vector(x0)
    t0 = float(max(f0[:2])) if f0 is not None else 5.0
    z0 = np.concatenate([x0, [t0]])
    bounds = [*zip(prob.lower, prob.upper, strict=True), (0.0, 10.0)]
    res = minimize(lambda z: z[n], z0, jac=lambda z: np.eye(n + 1)[n], method="SLSQP",
                   bounds=bounds, constraints=[{"type": "ineq", "fun": values, "jac": jac}],
                   options={"maxiter": iterations, "ftol": 1e-9})
    return np.clip(res.x[:n], prob.lower, prob.upper)


def tune(prob: Problem, starts: list[Array], *, nm_evaluations: int = 1500,
         log: Callable[[str], None] = print) -> Array:
    """Nelder-Mead on the penalty then SLSQP from each start; the best feasible point met."""
    from scipy.optimize import minimize

    for i, x0 in enumerate(starts):
        t0 = time.perf_counter()
        res = minimize(prob.penalty, x0, method="Nelder-Mead",
                       options={"maxfev": nm_evaluations, "xatol": 1e-4, "fatol": 1e-6,
                                "adaptive": True})
        x1 = np.clip(res.x, prob.lower, prob.upper)
        m1 = prob.measure(x1)
        x2 = _slsqp(prob, x1)
        m2 = prob.measure(x2)
        c1 = f"{m1.comfort:.4f} feasible {m1.feasible}" if m1 is not None else "unmeasured"
        c2 = f"{m2.comfort:.4f} feasible {m2.feasible}" if m2 is not None else "unmeasured"
        best = f"{prob.best[0]:.4f}" if prob.best else "none"
        log(f"  start {i}: Nelder-Mead {c1}; SLSQP {c2}; best feasible so far {best} "
            f"({time.perf_counter() - t0:.0f} s, {prob.evaluations} evaluations)")
    if prob.best is None:
        raise RuntimeError("no feasible fixed-structure controller found")
    return prob.best[1]


def default_starts() -> list[Array]:
    """Fixed starts (scaled coordinates): a skyhook, a body-over-seat one, a pitch-heavy one."""
    return [np.array([3, 3, 1, 1, 0.5, 0.5, 0, 0, 1, 0.3, 3.0]),
            np.array([4, 2, -2, -1, 0.0, 0.0, 1, 1, 1, 0.2, 3.0]),
            np.array([5, 2, 3, 1, 1.0, 0.0, 3, 3, 1, 0.4, 3.0])]


def report(prob: Problem, x: Array, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Print and return the measures of ``x``."""
    m = prob.measure(x)
    if m is None:
        raise RuntimeError("the tuned controller cannot be measured")
    log(f"  comfort {m.comfort:.6f} (parts {', '.join(f'{p:.6f}' for p in m.parts['comfort'])})"
        f", feasible {m.feasible}; target {TARGET}: {'met' if m.comfort <= TARGET else 'missed'}")
    worst = sorted(m.constraints.items(), key=lambda kv: -kv[1])
    for k, v in worst:
        log(f"    {k:44s} {v:+.6f}")
    return {"comfort": float(m.comfort), "parts": [float(p) for p in m.parts["comfort"]],
            "feasible": bool(m.feasible),
            "constraints": {k: float(v) for k, v in m.constraints.items()},
            "robust": {k: float(v) for k, v in m.robust.items() if math.isfinite(v)}}


def check(prob: Problem, x: Array, *, seed: int = 28, draws: int = 200,
          log: Callable[[str], None] = print) -> dict[str, Any]:
    """The independent checks of ``x``: the tolerance check on the actuator-gain corners
    and ``draws`` seeded cars within the tolerances (nominal controller at every speed: its
    gains are fixed), and the time-domain verification of a run's front
    (:data:`~halfcar_tune.study.verification.front.FRONT_SETTINGS`)."""
    from halfcar_tune.compute.tolerance import check_tolerances, gain_draws, model_draws
    from halfcar_tune.study.verification.front import FRONT_SETTINGS
    from halfcar_tune.study.verification.verify import verify_controller

    ctrl = prob.controller(x)
    t0 = time.perf_counter()
    cars = gain_draws() + model_draws(np.random.default_rng(seed), draws, ctrl.B.shape[1])
    tol = check_tolerances(prob.plant, cars, controller=(prob.sp, ctrl))
    log(f"  tolerances ({time.perf_counter() - t0:.1f} s): {tol.summary()}")
    t0 = time.perf_counter()
    v = verify_controller(prob.plant, ctrl, prob.sp, rng=np.random.default_rng([seed, 0]),
                          label="fixed structure", settings=FRONT_SETTINGS)
    log(f"  time-domain verification ({time.perf_counter() - t0:.1f} s): "
        f"{'pass' if v.passes else 'fail'}" + "".join(f"\n    {r}" for r in v.reasons))
    for var in ("xp1_acc", "xp2_acc", "f1", "f2"):
        key = f"{var}_cmd" if var in ("f1", "f2") else var
        log(f"    {var}: linear x90 {v.linear_x90[var]:.5g}, simulated "
            f"{v.simulated_x90[key]:.5g} +- {v.ci[key]:.2g}")
    return {"tolerance_passed": tol.passed, "tolerance_cars": len(cars),
            "tolerance_worst_ratio": float(tol.worst.ratio), "verification_passes": v.passes,
            "verification_reasons": list(v.reasons)}


def save(gains: Any, measured: dict[str, Any], wall: float, path: Path = GAINS_FILE) -> None:
    data = {"scenario": SCENARIO, "gains": gains.to_dict(), **measured,
            "tuning_wall_time_s": wall,
            "note": "bench/fixed_structure.py (python -m bench fixed): Nelder-Mead on a "
                    "penalty, then SLSQP on the epigraph form, every constraint of "
                    "measure_lqg_controller <= 0"}
    path.write_text(json.dumps(data, indent=2) + "\n")


def bench_fixed(*, write: bool = False, quick: bool = False) -> None:
    """The section: tune, report, check, and (``write``) store the gains."""
    from halfcar_tune.compute.fixed_structure import FixedStructureGains

    print("fixed. the fixed-structure output-feedback reference on paper-sensors (issue 28)")
    prob = Problem()
    starts = []
    if GAINS_FILE.exists():
        stored = FixedStructureGains.from_dict(json.loads(GAINS_FILE.read_text())["gains"])
        starts.append(to_vector(stored))
    if not quick or not starts:
        starts += default_starts()
    t0 = time.perf_counter()
    x = tune(prob, starts)
    wall = time.perf_counter() - t0
    print(f"  tuned in {wall:.1f} s wall, {prob.evaluations} evaluations")
    measured = report(prob, x)
    gains = from_vector(x)
    print(f"  gains {json.dumps(gains.to_dict())}")
    checked = check(prob, x)
    if write:
        save(gains, measured | checked, wall)
        print(f"  written to {GAINS_FILE}")


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.fixed_structure")
    parser.add_argument("--save", action="store_true", help=f"write the gains to {GAINS_FILE}")
    parser.add_argument("--quick", action="store_true",
                        help="start from the stored gains alone (when there are any)")
    args = parser.parse_args()
    bench_fixed(write=args.save, quick=args.quick)


if __name__ == "__main__":
    main()
