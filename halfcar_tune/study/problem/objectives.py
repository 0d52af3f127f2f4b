"""What one search trial measures: the engine's x90 map turned into objectives and constraints.

* ``comfort``: ``max(xp1_acc, xp2_acc) / acc_limit`` (or the ISO 2631 Wk-weighted pair);
* ``handling``: the larger over the two wheels of the tyre-deflection x90 divided by that
  wheel's static tyre deflection under gravity (below 1, the tyre keeps contact with 90 %
  probability);
* ``force``: ``max(f1, f2) / force_limit``;
* constraints, one per Table 3 variable: ``x90 / limit - 1`` (feasible when all <= 0), and
  those of the scenario's buildability limits (:mod:`halfcar_tune.model.buildable`) that are
  set: ``travel1 ... tyre2`` (``x90 / limit - 1``), ``saturation:f1, f2`` (the force x90 over
  the x90 at which the actuator's force exceeds ``max_force`` with the given probability),
  ``damping`` (``1 - zeta_min / min_damping``), ``step_force:f1, f2`` (``(f_s / (m
  max_force))^2 - 1`` for the steady force after the road step, ``m`` the
  :data:`STEP_FORCE_MARGIN`) and ``noise_force:f1, f2`` (the force
  standard deviation from sensor noise over its limit, minus 1);
* the ``penalty`` score (single objective):
  ``comfort + PENALTY_LAMBDA * sum(max(0, x90_i/limit_i - 1)^2)``, plus
  ``INFEASIBLE_OFFSET`` for any infeasible trial. A quadratic penalty alone cannot rank every
  feasible trial above every infeasible one (a violation of 1e-6 costs 1e-12 lambda), so the
  offset does: a feasible comfort is at most 1 (raw) or about 1.06 (Wk, whose gain peaks
  at 1.054), below the offset of 2.

On a scenario with operating conditions (``[[conditions]]``) the design is made on the
nominal plant and measured on every condition (:mod:`halfcar_tune.compute.robust`): each
objective is its worst case over the conditions (each condition's handling divides by that
condition's own static tyre deflections), the constraints are every Table 3 limit on every
condition, named ``<condition>:<variable>``, and ``x90`` is the worst case of each response
over the conditions (so the limits hold on every condition exactly when every worst-case
x90 is within its limit, the limits being the same on all).

With ``controller="lqg"`` (a scenario with ``[sensors]``) the design of the weights is their
sampled LQG controller (:func:`~halfcar_tune.compute.lqg.lqg_design` on the scenario's
sampled plant: its sensors, rate and delay, and the ``[actuator] bandwidth`` lag if set) and
the x90 are the exact statistics of the sampled loop at the sample instants
(:func:`~halfcar_tune.compute.lqg_statistics.evaluate_lqg`), through the same objectives and
limits; a loop that cannot be designed or is unstable raises (a failed trial). Its
``spectral_abscissa`` is the continuous equivalent ``ln(rho) / T`` [1/s] of the loop's
spectral radius ``rho``. With the raw comfort the Wk filters are not sampled (a fifth fewer
states) and the Wk x90 are NaN. The scenario's ``[lqg]`` structure (recovery, washout, travel
stiffness: :func:`lqg_controller`) makes the controller. The gain's buildability constraints
keep their names and hold the loop that runs (:func:`_lqg_loop_constraints`: every mode's
damping, the filter's included, and the loop's steady force after the step); the noise force
is the regulator's. With ``[robustness]`` limits, their constraints
(:func:`~halfcar_tune.compute.robustness.robustness_constraints`) hold on the nominal car, for
both controllers. There are no exact gradients for it
(:func:`measure_sensitivity` raises; the refinement uses forward differences).

Longer than 600 lines because the trial's measures, their exact Jacobians and the LQG measures
must name and order the same constraints; one module keeps them in step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from statistics import NormalDist
from typing import Any

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.buildable import GainMeasures, gain_measures, gain_measures_jacobian
from halfcar_tune.compute.design import Design, bryson, lqr_problem
from halfcar_tune.compute.evaluate import (
    LAMBDA90,
    Plant,
    evaluate_design,
    evaluate_many,
    make_design,
    make_designs,
)
from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.compute.riccati import LqrProblem
from halfcar_tune.compute.robust import (
    RobustEvaluation,
    RobustPlant,
    evaluate_robust_design,
    prepare_robust,
)
from halfcar_tune.compute.robust_lqg import structured_lqg_design, structured_lqg_of_gain
from halfcar_tune.compute.robustness import (
    lqg_loop_damping,
    robustness_constraints,
    slowest_gain_case,
    slowest_saturated_case,
)
from halfcar_tune.compute.sampled import SampledPlant, sample_plant
from halfcar_tune.compute.sensitivity import (
    X90Sensitivity,
    x90_gain_sensitivity,
    x90_sensitivity,
)
from halfcar_tune.compute.static import controller_dc_gain, lqg_step_force
from halfcar_tune.compute.weighting import GainSpec, gain_design
from halfcar_tune.errors import DesignError, EvaluationError, HalfcarError, ParameterError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Limits, Weights
from halfcar_tune.model.vehicle import static_deflection
from halfcar_tune.study.problem.robustness_terms import (
    lqg_robust_measures,
    robust_summary,
    state_robust_constraints,
    state_robust_jacobian,
)

__all__ = [
    "CONTROLLERS",
    "INFEASIBLE_OFFSET",
    "OBJECTIVES",
    "PENALTY_LAMBDA",
    "STEP_FORCE_MARGIN",
    "MeasureSensitivity",
    "TrialMeasures",
    "design",
    "design_state_names",
    "lqg_controller",
    "lqg_problem",
    "measure",
    "measure_design",
    "measure_gain_sensitivity",
    "measure_lqg",
    "measure_lqg_controller",
    "measure_lqg_sensitivity",
    "measure_many",
    "measure_sensitivity",
    "measures_from_x90",
    "regulated_gain",
    "robust_measures",
    "sampled_plant",
]

CONTROLLERS = ("state", "lqg")
"""The designs a trial measures: ``state``, the weights' continuous state-feedback gain (the
paper's); ``lqg``, their sampled LQG controller on the scenario's ``[sensors]`` (see the
module docstring)."""

CArray = NDArray[np.complex128]

OBJECTIVES: tuple[str, ...] = ("comfort", "handling", "force")
PENALTY_LAMBDA = 10.0
"""Weight of the squared relative limit violations in the penalty score."""
INFEASIBLE_OFFSET = 2.0
"""Added to the penalty score of any infeasible trial (see the module docstring)."""
STEP_FORCE_MARGIN = 0.9
"""The steady force after the road step may use this fraction of ``max_force`` [-]: a design
at the constraint then holds 10 % in reserve, and the time-domain check (which fails a
steady force above ``max_force``) does not hang on rounding."""


@dataclass(frozen=True)
class TrialMeasures:
    """Objectives, constraints and the full x90 map of one design."""

    x90: dict[str, float]
    comfort: float
    handling: float
    force: float
    constraints: dict[str, float]
    """``x90/limit - 1`` per Table 3 variable."""
    spectral_abscissa: float
    parts: dict[str, tuple[float, ...]] = field(default_factory=dict)
    """Each objective's terms (front and rear, or driver and passenger; on every condition
    of a robust scenario), whose largest is the objective: the smooth pieces a local solver
    constrains one by one."""
    conditions: Mapping[str, TrialMeasures] = field(default_factory=dict)
    """Per condition of a robust scenario, its own measures (empty for a nominal one)."""
    gain: dict[str, float] = field(default_factory=dict)
    """What the tables show of the design's gain (:func:`gain_summary`; empty without one)."""
    worst_condition: Mapping[str, str] = field(default_factory=dict)
    """Per objective (``comfort, handling, force``) and per response, the condition where it
    is worst (empty for a nominal scenario)."""
    robust: dict[str, float] = field(default_factory=dict)
    """The design's robustness summary (:data:`~halfcar_tune.study.problem.robustness_terms.
    ROBUST_COLUMNS`) when the scenario sets ``[robustness]`` limits (empty otherwise)."""
    margin_dips: tuple[float, ...] = ()
    """The frequencies [Hz] of the disk margin's refined dips (of an LQG controller measured
    with ``[robustness]`` limits; empty otherwise): where a gain solve's forward differences
    evaluate the margin."""
    slowest_gain_case: str = ""
    """The actuator-gain case the ``gain_stability`` constraint holds (of an LQG controller;
    empty otherwise): the one a gain solve's forward differences evaluate."""
    slowest_saturated_case: str = ""
    """The saturated case the ``saturated_stability`` constraint holds (of an LQG
    controller; empty otherwise), likewise."""

    @property
    def feasible(self) -> bool:
        return all(v <= 0 for v in self.constraints.values())

    @property
    def score(self) -> float:
        """The penalty-mode objective."""
        viol = sum(max(0.0, c) ** 2 for c in self.constraints.values())
        return self.comfort + PENALTY_LAMBDA * viol + (0.0 if self.feasible else INFEASIBLE_OFFSET)

    def values(self, mode: str) -> list[float]:
        return [self.comfort, self.handling, self.force] if mode == "pareto" else [self.score]

    def condition_attrs(self) -> dict[str, Any]:
        """What a trial stores beyond ``x90`` on a robust scenario: ``x90_conditions``
        (condition -> the x90 of every Table 3 variable and of ``tyre1, tyre2`` [SI units])
        and ``worst_condition`` (objective -> condition); empty for a nominal scenario."""
        if not self.conditions:
            return {}
        keep = (*TABLE3_VARIABLES, "tyre1", "tyre2")
        return {"x90_conditions": {c: {v: m.x90[v] for v in keep}
                                   for c, m in self.conditions.items()},
                "worst_condition": {k: self.worst_condition[k] for k in OBJECTIVES}}


@lru_cache(maxsize=16)
def _static_tyre(plant: Plant) -> tuple[float, float]:
    s = static_deflection(plant.car)
    return s["tyre1"], s["tyre2"]


@lru_cache(maxsize=16)
def _table3_limits(limits: Limits) -> tuple[tuple[str, float], ...]:
    """``(name, limit)`` per Table 3 variable (cached: the inner loop reads them per design)."""
    values = limits.as_dict()
    return tuple((v, values[v]) for v in TABLE3_VARIABLES)


_Terms = tuple[dict[str, tuple[tuple[str, float], ...]], tuple[tuple[str, str, float], ...]]


def force_limits(plant: Plant) -> tuple[float, float]:
    """The largest force of each actuator [N]: the scenario's ``[actuator] max_force``, else
    its ``[limits]`` force limits."""
    s = plant.scenario
    return s.actuator.force_limits(s.limits.f1, s.limits.f2)


def saturation_x90(max_force: float, probability: float) -> float:
    """The force x90 [N] at which a zero-mean Gaussian force exceeds ``max_force`` [N] in
    magnitude with ``probability`` [-]: ``LAMBDA90 max_force / z``, ``z`` the standard normal
    quantile of ``1 - probability / 2``."""
    return LAMBDA90 * max_force / NormalDist().inv_cdf(1.0 - probability / 2.0)


@lru_cache(maxsize=32)
def _terms(plant: Plant, comfort: str) -> _Terms:
    """Every part and constraint as a response divided by a scale: ``objective -> ((response,
    divisor), ...)`` for the parts (``x90 / divisor``) and ``(name, response, limit)`` for the
    constraints on an x90 (``x90 / limit - 1``), SI units (cached: the inner loop reads them)."""
    lim = plant.scenario.limits
    acc = ("xp1_acc_wk", "xp2_acc_wk") if comfort == "wk" else ("xp1_acc", "xp2_acc")
    t1, t2 = _static_tyre(plant)
    parts: dict[str, tuple[tuple[str, float], ...]] = {
        "comfort": ((acc[0], lim.xp1_acc), (acc[1], lim.xp2_acc)),
        "handling": (("tyre1", t1), ("tyre2", t2)),
        "force": (("f1", lim.f1), ("f2", lim.f2))}
    b = plant.scenario.buildable
    cons = [(v, v, limit) for v, limit in _table3_limits(lim)]
    cons += [(v, v, limit) for v, limit in b.response_limits]
    if b.saturation_probability is not None:
        for v, fmax in zip(("f1", "f2"), force_limits(plant), strict=True):
            cons.append((f"saturation:{v}", v, saturation_x90(fmax, b.saturation_probability)))
    return parts, tuple(cons)


STEP_HEIGHT_SHOWN = 0.05
"""Road step [m] whose steady force the tables show when a scenario sets no ``step_height``."""


def _closed_loop_eig(plant: Plant, d: Design, own: bool) -> tuple[CArray, CArray]:
    """Eigenvalues and right eigenvectors of ``A - B K`` on ``plant``: the design's own
    (``own``: the plant it was made on), else solved for this plant (a condition's)."""
    if own:
        return d.eigvals, d.eigvecs
    lam, V = np.linalg.eig(plant.car.A - plant.car.B @ d.K)
    return lam, V


def _gain_measures(plant: Plant, d: Design, own: bool = True) -> GainMeasures:
    b = plant.scenario.buildable
    return gain_measures(plant.car, d.K, _closed_loop_eig(plant, d, own)[0],
                         step_height=b.step_height or STEP_HEIGHT_SHOWN,
                         position_noise=b.position_noise, rate_noise=b.rate_noise)


def gain_summary(d: Design, g: GainMeasures) -> dict[str, float]:
    """What the tables show of a gain: ``min_damping`` [-], ``gain_position`` (largest
    ``|K|`` over the displacement states [N/m, N/rad]), ``gain_rate`` (over the rates
    [N s/m, N s/rad]), ``step_force_f1, f2`` (steady force after the road step [N]) and
    ``noise_force_f1, f2`` (force s.d. from sensor noise [N])."""
    return _gain_summary(d.K, g)


def _gain_summary(K: NDArray[np.float64], g: GainMeasures) -> dict[str, float]:
    """:func:`gain_summary` of a static gain ``K`` (2, 12) on the plant state."""
    n = K.shape[1] // 2
    return {"min_damping": g.min_damping,
            "gain_position": float(np.abs(K[:, :n]).max()),
            "gain_rate": float(np.abs(K[:, n:]).max()),
            "step_force_f1": float(g.step_force[0]), "step_force_f2": float(g.step_force[1]),
            "noise_force_f1": float(g.noise_force[0]),
            "noise_force_f2": float(g.noise_force[1])}


def _gain_constraints(plant: Plant, g: GainMeasures) -> dict[str, float]:
    """The buildability constraints of the gain alone (damping, step force, noise force)."""
    b = plant.scenario.buildable
    out: dict[str, float] = {}
    if b.min_damping is not None:
        out["damping"] = 1.0 - g.min_damping / b.min_damping
    if b.step_height is not None:
        for i, fmax in enumerate(force_limits(plant)):
            cap = STEP_FORCE_MARGIN * fmax
            out[f"step_force:f{i + 1}"] = float(g.step_force[i] / cap) ** 2 - 1.0
    if b.noise_force is not None:
        for i in range(2):
            out[f"noise_force:f{i + 1}"] = float(g.noise_force[i]) / b.noise_force - 1.0
    return out


def _lqg_gain_constraints(plant: Plant, sp: SampledPlant, ctrl: LqgController
                          ) -> tuple[dict[str, float], dict[str, float]]:
    """:func:`_gain_constraints` (the same names) of a sampled LQG controller's regulator,
    and :func:`gain_summary` of the same measures (the ``trials.csv`` columns
    ``min_damping ... noise_force_f2``; ``gain_position`` and ``gain_rate`` of ``K_x``).

    * ``damping``: of the regulator's closed-loop modes, the eigenvalues ``z`` of ``Phi -
      Gam K`` over the regulated state, mapped to ``s = ln(z) / T`` (a mode at ``z = 0``
      counts as damped). The Kalman filter's error modes are modes of the loop too, but they
      do not depend on the weights (one filter per sensor set), so they are left out: the
      search could not move them.
    * ``step_force`` and ``noise_force``: of the regulator's static gain on the plant state,
      ``K_x`` (with an actuator lag, whose steady force equals its command, ``(I + K_f)^-1
      K_x``), as for a state feedback: the steady force after the road step assumes the
      filter's estimate settles on the true state, and the noise force is the state-feedback
      measure of the gain (the sensors' own noise is in the LQG force x90 already, exactly).

    Cheap (an eigenvalue problem of the regulated state's size) beside the evaluation.
    """
    b = plant.scenario.buildable
    ix = sp.i_x
    Phi = sp.Phi[np.ix_(ix, ix)]
    Kx = regulated_gain(sp, ctrl.K)
    z = np.linalg.eigvals(Phi - sp.Gam[ix] @ Kx).astype(np.complex128)
    r = np.abs(z)
    s = np.where(r > 0, np.log(np.where(r > 0, z, 1.0)) / sp.sample_time, -1.0 + 0.0j)
    K = np.asarray(Kx[:, :12], dtype=float)
    if Kx.shape[1] > 12:  # the actuator forces: at rest f = u = -K_x x - K_f f
        K = np.asarray(np.linalg.solve(np.eye(2) + Kx[:, 12:14], K), dtype=float)
    g = gain_measures(plant.car, K, s, step_height=b.step_height or STEP_HEIGHT_SHOWN,
                      position_noise=b.position_noise, rate_noise=b.rate_noise)
    return _gain_constraints(plant, g), _gain_summary(K, g)


def regulated_gain(sp: SampledPlant, K: NDArray[np.float64]) -> NDArray[np.float64]:
    """The columns of a regulator gain ``K`` [N per state unit] over ``sp``'s regulated state
    (the plant, then the actuator forces with a lag): ``K`` itself, or the regulated columns
    of a gain over the whole design state (its road-filter and delay columns left out)."""
    K = np.asarray(K, dtype=float)
    if K.shape[1] == sp.i_s.size and sp.i_s.size != sp.i_x.size:
        return np.asarray(K[:, np.searchsorted(sp.i_s, sp.i_x)], dtype=float)
    return K


def design_state_names(sp: SampledPlant) -> tuple[str, ...]:
    """The names of ``sp``'s design state, the columns of an LQG regulator gain searched
    directly: the plant's states, ``road`` and ``pade0 ...`` (the road filter and the
    rear wheel's delay), then ``f1, f2`` with an actuator lag."""
    return tuple(sp.states[int(i)] for i in sp.i_s)


def _lqg_loop_constraints(plant: Plant, sp: SampledPlant, ctrl: LqgController
                          ) -> tuple[dict[str, float], dict[str, float]]:
    """:func:`_gain_constraints` (the same names) of the sampled loop that runs, and the
    tables' summary of it (:func:`gain_summary`'s keys):

    * ``damping``: of every mode the controller moves, its filter's and its buffer's
      included (:func:`~halfcar_tune.compute.robustness.lqg_loop_damping`);
    * ``step_force``: the loop's steady force after the road step under both wheels
      (:func:`~halfcar_tune.compute.static.lqg_step_force`: zero for a controller of
      relative and inertial-rate sensors, whatever its gains);
    * ``noise_force``: the regulator's static gain on the plant state under the state
      noise model, as before (:func:`_lqg_gain_constraints`; the sensors' own noise is in
      the force x90 exactly).

    The summary's ``gain_position`` and ``gain_rate`` are the controller's static gains on
    the travel sensors [N/m] and on the others [N per unit]; its ``noise_force_*`` are the
    regulator's, those of the ``noise_force`` constraints.
    """
    b = plant.scenario.buildable
    damping = lqg_loop_damping(sp, ctrl)
    if sp.delay_samples > 0:
        Cc, Dc = ctrl.apply_row, np.zeros((2, sp.Cy.shape[0]))
    else:
        Cc, Dc = ctrl.C, ctrl.D
    K0 = controller_dc_gain(ctrl.A, ctrl.B, Cc, Dc)
    step = lqg_step_force(plant.car, sp.meas.names, K0, b.step_height or STEP_HEIGHT_SHOWN)
    regulator, regulator_summary = _lqg_gain_constraints(plant, sp, ctrl)
    out: dict[str, float] = {}
    if b.min_damping is not None:
        out["damping"] = 1.0 - float(damping.min()) / b.min_damping
    if b.step_height is not None:
        for i, fmax in enumerate(force_limits(plant)):
            out[f"step_force:f{i + 1}"] = float(step[i] / (STEP_FORCE_MARGIN * fmax)) ** 2 - 1
    for k, v in regulator.items():
        if k.startswith("noise_force"):
            out[k] = v
    travel = [i for i, s in enumerate(sp.meas.names) if s.startswith("travel")]
    rates = [i for i, s in enumerate(sp.meas.names) if not s.startswith("travel")]
    summary = {"min_damping": float(damping.min()),
               "gain_position": float(np.abs(K0[:, travel]).max()) if travel else math.nan,
               "gain_rate": float(np.abs(K0[:, rates]).max()) if rates else math.nan,
               "step_force_f1": float(step[0]), "step_force_f2": float(step[1])}
    summary.update({k: v for k, v in regulator_summary.items() if k.startswith("noise_force")})
    return out, {k: v for k, v in summary.items() if math.isfinite(v)}


def _gain_constraints_jacobian(plant: Plant, d: Design, dK: NDArray[np.float64],
                               own: bool = True
                               ) -> tuple[dict[str, float], list[NDArray[np.float64]]]:
    """:func:`_gain_constraints` of the design on ``plant`` and the rows of their Jacobian
    along ``dK`` (10, 2, 12), in its order, from one eigen-decomposition of the closed loop
    (``own``: ``plant`` is the one the design was made on, see :func:`_closed_loop_eig`)."""
    b = plant.scenario.buildable
    if b.min_damping is None and b.step_height is None and b.noise_force is None:
        return {}, []
    lam, V = _closed_loop_eig(plant, d, own)
    V_inv = (d.eigvecs_inv if own and d.eigvecs_inv is not None
             else np.linalg.inv(V).astype(np.complex128))
    kw = {"step_height": b.step_height or STEP_HEIGHT_SHOWN,
          "position_noise": b.position_noise, "rate_noise": b.rate_noise}
    g = gain_measures(plant.car, d.K, lam, **kw)
    j = gain_measures_jacobian(plant.car, d.K, lam, V, V_inv, dK, **kw)
    rows: list[NDArray[np.float64]] = []
    if b.min_damping is not None:
        rows.append(-j.damping[int(np.argmin(g.damping))] / b.min_damping)
    if b.step_height is not None:
        for i, fmax in enumerate(force_limits(plant)):
            rows.append(2.0 * g.step_force[i] * j.step_force[i] / (STEP_FORCE_MARGIN * fmax)**2)
    if b.noise_force is not None:
        for i in range(2):
            rows.append(j.noise_force[i] / b.noise_force)
    return _gain_constraints(plant, g), rows


def measures_from_x90(plant: Plant, x90: dict[str, float], *, comfort: str = "raw",
                      spectral_abscissa: float = math.nan, design: Design | None = None,
                      own: bool = True) -> TrialMeasures:
    """Objectives and constraints from an x90 map (see the module docstring); the gain's own
    buildability constraints come from ``design`` (none without one), on ``plant`` (``own``:
    the plant the design was made on; else, a condition's, its closed loop is solved)."""
    spec, limits = _terms(plant, comfort)
    constraints = {name: x90[v] / limit - 1.0 for name, v, limit in limits}
    gain: dict[str, float] = {}
    robust: dict[str, float] = {}
    if design is not None and design.problem is not None:
        g = _gain_measures(plant, design, own)
        constraints.update(_gain_constraints(plant, g))
        gain = gain_summary(design, g)
        if own and plant.scenario.robustness.any:  # on the car the design was made for
            rc, robust = state_robust_constraints(plant, design.K)
            constraints.update(rc)
    parts: dict[str, tuple[float, ...]] = {
        k: tuple(x90[v] / scale for v, scale in terms) for k, terms in spec.items()}
    return TrialMeasures(
        x90=x90,
        comfort=max(parts["comfort"]),
        handling=max(parts["handling"]),
        force=max(parts["force"]),
        constraints=constraints,
        spectral_abscissa=spectral_abscissa,
        parts=parts,
        gain=gain,
        robust=robust,
    )


def robust_measures(rp: RobustPlant, ev: RobustEvaluation, *, comfort: str = "raw"
                    ) -> TrialMeasures:
    """Worst-case objectives and every condition's constraints of a robust evaluation (see
    the module docstring); the gain's own buildability constraints hold on every condition's
    plant, named ``<condition>:<name>`` as the others."""
    per = {name: measures_from_x90(p, dict(x90), comfort=comfort, spectral_abscissa=sa,
                                   design=ev.design, own=name == rp.names[0])
           for name, p, x90, sa in zip(rp.names, rp.plants, ev.x90, ev.spectral_abscissae,
                                       strict=True)}
    worst: dict[str, str] = {}
    values: dict[str, float] = {}
    for k in OBJECTIVES:
        scores = [float(getattr(m, k)) for m in per.values()]
        name = rp.names[int(np.argmax(scores))]  # the first of equal ones
        worst[k], values[k] = name, getattr(per[name], k)
    worst.update(ev.worst_condition)
    return TrialMeasures(
        x90=ev.worst_x90,
        comfort=values["comfort"],
        handling=values["handling"],
        force=values["force"],
        constraints={f"{c}:{v}": value for c, m in per.items()
                     for v, value in m.constraints.items()},
        spectral_abscissa=ev.spectral_abscissa,
        parts={k: tuple(t for m in per.values() for t in m.parts[k]) for k in OBJECTIVES},
        conditions=per,
        gain=per[rp.names[0]].gain,
        worst_condition=worst,
        robust=per[rp.names[0]].robust,
    )


def measure(plant: Plant, method: str, weights: Weights | GainSpec, *, comfort: str = "raw",
            controller: str = "state") -> TrialMeasures:
    """Design, evaluate and measure one weight set, or one gain (:func:`design`; raises
    DesignError/EvaluationError; a linear-algebra failure on extreme numbers, such as a mass
    of 1e-308 kg, is an EvaluationError too). On a scenario with operating conditions the
    design is made on ``plant`` (the nominal) and measured on every condition
    (:func:`robust_measures`). ``controller``: :data:`CONTROLLERS` (``lqg``:
    :func:`measure_lqg`: of a gain, the regulator gain of an LQG gain design)."""
    if controller == "lqg":
        return measure_lqg(plant, method, weights, comfort=comfort)
    if controller != "state":
        raise ParameterError(f"unknown controller {controller!r} "
                             f"(known: {', '.join(CONTROLLERS)})")
    return measure_design(plant, design(plant, method, weights), comfort=comfort)


@lru_cache(maxsize=16)
def sampled_plant(plant: Plant, wk: bool = False) -> SampledPlant:
    """The sampled plant the LQG designs of ``plant``'s scenario are made and measured on:
    its ``[sensors]`` (rate, delay, noise) and its ``[actuator] bandwidth`` lag if set;
    ``wk``: with the Wk filters (cached per plant).

    Raises
    ------
    ParameterError
        The scenario has no ``[sensors]``, or has operating conditions.
    """
    s = plant.scenario
    if s.sensors is None:
        raise ParameterError(f"the LQG controller needs a scenario with a [sensors] block; "
                             f"{s.name} has none (see docs/sensors.md)")
    return sample_plant(plant, s.sensors, actuator_bandwidth=s.actuator.bandwidth, wk=wk)


def lqg_problem(plant: Plant, method: str, weights: Weights) -> LqrProblem:
    """The continuous weighted problem of ``method`` (``cm`` or ``adm``) and ``weights`` on
    ``plant`` (Bryson's rule), the one the design of :func:`design` solves (equal to its
    :attr:`~halfcar_tune.compute.design.Design.problem` to rounding), without solving it: the
    LQG controller samples the problem, not the continuous gain.

    Raises
    ------
    DesignError
        ``method`` is neither ``cm`` nor ``adm``.
    """
    if method not in ("cm", "adm"):
        raise DesignError(f"the LQG controller needs method cm or adm, not {method!r}")
    s = plant.scenario
    Q, R, S = bryson(weights, s.limits, s.velocity_weights)
    return lqr_problem(plant.car, Q, R, S if method == "adm" else None)


def measure_lqg(plant: Plant, method: str, weights: Weights | GainSpec, *,
                comfort: str = "raw") -> TrialMeasures:
    """:func:`measure` of the sampled LQG controller of ``weights`` (see the module
    docstring), or of a regulator gain searched directly (a :class:`GainSpec` over the
    regulated state: :func:`lqg_controller`).

    Raises
    ------
    ParameterError
        The scenario has no ``[sensors]`` (:func:`sampled_plant`), or the gain does not fit.
    DesignError, EvaluationError
        No design, or the sampled loop is unstable or its covariance not finite (the
        message says which).
    """
    if plant.scenario.conditions is not None:
        return _measure_lqg_conditions(plant, method, weights, comfort)
    sp = sampled_plant(plant, comfort == "wk")
    try:
        ctrl = lqg_controller(plant, method, weights, sp)
    except np.linalg.LinAlgError as exc:
        raise EvaluationError(f"linear algebra failed: {exc}") from None
    return measure_lqg_controller(plant, sp, ctrl, comfort=comfort)


def _measure_lqg_conditions(plant: Plant, method: str, weights: Weights | GainSpec,
                            comfort: str) -> TrialMeasures:
    """:func:`measure_lqg` on a scenario with operating conditions: on each condition's car
    the controller the car runs there, the design of the nominal car at that condition's
    speed (the controller is scheduled on the speed the car measures, :func:`speed_schedule`;
    it does not know the masses, springs or roughness of the condition), measured on the
    condition's sampled plant (the whole loop's covariance and every constraint, the
    ``[robustness]`` limits included); then the worst case over the conditions as
    :func:`robust_measures` forms it (constraints named ``<condition>:<name>``).

    Raises
    ------
    DesignError, EvaluationError, ParameterError
        As :func:`measure_lqg`; a message from a condition begins ``condition '<name>':``.
    """
    rp = prepare_robust(plant)
    schedule = speed_schedule(plant, method, weights)
    nominal_speed = plant.scenario.road.speed
    per: dict[str, TrialMeasures] = {}
    for name, p in zip(rp.names, rp.plants, strict=True):
        sp = sampled_plant(p, comfort == "wk")
        try:
            speed = p.scenario.road.speed
            ctrl = (lqg_controller(plant, method, weights, sampled_plant(plant, comfort == "wk"))
                    if speed == nominal_speed else schedule(speed))
            # another car than the one its filter was made for: the whole loop's statistics
            per[name] = measure_lqg_controller(p, sp, replace(ctrl, plain=False)
                                               if name != rp.names[0] else ctrl,
                                               comfort=comfort)
        except np.linalg.LinAlgError as exc:
            raise EvaluationError(f"condition {name!r}: linear algebra failed: {exc}") from None
        except (DesignError, EvaluationError) as exc:
            raise type(exc)(f"condition {name!r}: {exc}") from None
    return combine_conditions(rp.names, per)


def combine_conditions(names: Sequence[str], per: Mapping[str, TrialMeasures]
                       ) -> TrialMeasures:
    """The worst case over operating conditions of per-condition measures (``names``: the
    nominal first): each objective the worst condition's, each response's x90 its largest,
    every condition's constraints named ``<condition>:<name>``, the nominal's gain and
    robustness summaries; :attr:`TrialMeasures.worst_condition` says where each objective
    and each response is worst."""
    worst: dict[str, str] = {}
    values: dict[str, float] = {}
    for k in OBJECTIVES:
        scores = [float(getattr(per[n], k)) for n in names]
        name = names[int(np.argmax(scores))]  # the first of equal ones
        worst[k], values[k] = name, getattr(per[name], k)
    x90: dict[str, float] = {}
    for v in per[names[0]].x90:
        col = [float(per[n].x90.get(v, math.nan)) for n in names]
        finite = [c for c in col if math.isfinite(c)]
        if not finite:
            x90[v] = math.nan
            continue
        i = int(np.nanargmax(np.array(col)))
        x90[v], worst[v] = col[i], names[i]
    first = per[names[0]]
    return TrialMeasures(
        x90=x90, comfort=values["comfort"], handling=values["handling"],
        force=values["force"],
        constraints={f"{c}:{k}": value for c in names for k, value in per[c].constraints.items()},
        spectral_abscissa=max(float(per[n].spectral_abscissa) for n in names),
        parts={k: tuple(t for n in names for t in per[n].parts[k]) for k in OBJECTIVES},
        conditions={n: per[n] for n in names}, gain=first.gain, worst_condition=worst,
        robust=first.robust, margin_dips=first.margin_dips)


def measure_lqg_controller(plant: Plant, sp: SampledPlant, ctrl: LqgController, *,
                           comfort: str = "raw", dips: Sequence[float] | None = None,
                           like: TrialMeasures | None = None) -> TrialMeasures:
    """:func:`measure` of the sampled controller ``ctrl`` on ``sp`` (``plant``'s
    :func:`sampled_plant`), whatever made it: its exact x90, the loop's buildability
    constraints and the scenario's ``[robustness]`` limits. ``dips``: the disk margin at
    these frequencies [Hz] alone (for the forward differences of a gain solve, at the dips of
    the point they start from); ``like``: the measures of the point forward differences
    start from, whose dips and slowest actuator-gain case alone are then evaluated (the
    margin and the gain stability to first order, at a third of the cost).

    Raises
    ------
    DesignError, EvaluationError
        The sampled loop is unstable or its covariance not finite.
    """
    cases = saturated = None
    if like is not None:
        dips = like.margin_dips or dips
        cases = (like.slowest_gain_case,) if like.slowest_gain_case else None
        saturated = (like.slowest_saturated_case,) if like.slowest_saturated_case else None
    try:
        ev = evaluate_lqg(sp, ctrl)
        rob = lqg_robust_measures(sp, ctrl, dips=dips, cases=cases, saturated=saturated)
        gain, summary = _lqg_loop_constraints(plant, sp, ctrl)
    except np.linalg.LinAlgError as exc:
        raise EvaluationError(f"linear algebra failed: {exc}") from None
    m = measures_from_x90(plant, dict(ev.x90), comfort=comfort,
                          spectral_abscissa=math.log(ev.spectral_radius) / sp.sample_time)
    m.constraints.update(gain)
    robust: dict[str, float] = {}
    if plant.scenario.robustness.any:
        m.constraints.update(robustness_constraints(rob, plant.scenario.robustness))
        robust = robust_summary(rob)
    return replace(m, gain=summary, robust=robust,
                   margin_dips=tuple(float(f) for f in rob.disk_margin.dips),
                   slowest_gain_case=slowest_gain_case(rob),
                   slowest_saturated_case=slowest_saturated_case(rob))


def lqg_controller(plant: Plant, method: str, weights: Weights | GainSpec,
                   sp: SampledPlant | None = None) -> LqgController:
    """The sampled controller of ``weights`` that ``plant``'s scenario runs: the LQG design
    of :func:`lqg_problem` on :func:`sampled_plant` (or ``sp``) with the scenario's ``[lqg]``
    structure (:func:`~halfcar_tune.compute.robust_lqg.structured_lqg_design`; the plain
    LQG controller without one). Of a :class:`GainSpec` (a regulator gain searched directly,
    over the regulated state, an LQG study's gain design): the same structure and filter
    with that regulator (:func:`~halfcar_tune.compute.robust_lqg.structured_lqg_of_gain`).
    Every command that designs a study's controller uses it.

    Raises
    ------
    DesignError, EvaluationError, ParameterError
        As :func:`~halfcar_tune.compute.robust_lqg.structured_lqg_design`.
    """
    if sp is None:
        sp = sampled_plant(plant)
    if isinstance(weights, GainSpec):
        if weights.controller != "lqg":
            raise ParameterError("a state-feedback gain design has no LQG controller "
                                 "(--controller state)")
        names = design_state_names(sp)
        if weights.states and tuple(weights.states) != names:
            raise ParameterError(f"the LQG regulator gain's states ({', '.join(weights.states)}) "
                                 f"are not the design state of {plant.scenario.name}'s "
                                 f"sampled plant ({', '.join(names)})")
        return structured_lqg_of_gain(sp, weights.K, plant.scenario.lqg)
    return structured_lqg_design(sp, lqg_problem(plant, method, weights), plant.scenario.lqg)


def plant_at_speed(plant: Plant, speed: float) -> Plant:
    """``plant``'s car and road surface (its calibrated roughness kept) at ``speed`` [m/s]:
    the plant a table speed's controller is designed on (``plant`` itself at its own
    speed)."""
    from dataclasses import replace

    from halfcar_tune.compute.evaluate import prepare

    s = plant.scenario
    if speed == s.road.speed:
        return plant
    return prepare(replace(s, road=replace(s.road, speed=float(speed)), calibration=None))


def speed_schedule(plant: Plant, method: str, weights: Weights | GainSpec
                   ) -> Callable[[float], LqgController]:
    """``schedule(speed)``: the sampled controller of ``weights`` (:func:`lqg_controller`)
    designed on ``plant``'s car and road surface (its calibrated roughness kept) at the table
    speed nearest ``speed`` [m/s] (:func:`~halfcar_tune.model.schedule.scheduled_speed`):
    the controller a car scheduled on its measured speed runs there, the one the export
    writes for that speed. Each table speed is designed once."""
    from halfcar_tune.model.schedule import scheduled_speed

    nominal = plant.scenario.road.speed
    made: dict[float, LqgController] = {}

    def at(speed: float) -> LqgController:
        v = scheduled_speed(nominal, speed)
        if v not in made:
            made[v] = lqg_controller(plant_at_speed(plant, v), method, weights)
        return made[v]

    return at


def design(plant: Plant, method: str, weights: Weights | GainSpec) -> Design:
    """The design :func:`measure` measures: of ``method``'s Bryson weights, or of a gain
    (:class:`~halfcar_tune.compute.weighting.GainSpec`: ``method`` is then the method of the
    weights it was refined from, and not used). Raises DesignError, or EvaluationError for a
    linear-algebra failure."""
    try:
        if isinstance(weights, GainSpec):
            if weights.controller != "state":
                raise ParameterError("an LQG regulator gain is not a state feedback: it is "
                                     "measured as its sampled controller (--controller lqg)")
            return gain_design(plant.car, weights.K, weights.R)
        return make_design(plant, method, weights)
    except np.linalg.LinAlgError as exc:
        raise EvaluationError(f"linear algebra failed: {exc}") from None


_design = design
""":func:`design`, for the functions whose ``design`` parameter hides it."""


def measure_design(plant: Plant, d: Design, *, comfort: str = "raw") -> TrialMeasures:
    """:func:`measure` of a design made already (on the nominal ``plant``)."""
    try:
        if plant.scenario.conditions is not None:
            rp = prepare_robust(plant)
            return robust_measures(rp, evaluate_robust_design(rp, d), comfort=comfort)
        ev = evaluate_design(plant, d)
    except np.linalg.LinAlgError as exc:
        raise EvaluationError(f"linear algebra failed: {exc}") from None
    return measures_from_x90(plant, ev.x90, comfort=comfort,
                             spectral_abscissa=ev.spectral_abscissa, design=d)


def measure_many(plant: Plant, method: str, weights: Sequence[Weights | GainSpec], *,
                 comfort: str = "raw", controller: str = "state"
                 ) -> list[TrialMeasures | None]:
    """:func:`measure` of several weight sets, designed and evaluated together where the
    batched fast path allows (cm and adm on a nominal scenario, state feedback) and one by
    one otherwise: the same numbers to rounding. None where no design or evaluation exists
    (where :func:`measure` raises)."""
    if controller != "state":
        out_lqg: list[TrialMeasures | None] = []
        for w in weights:
            try:
                out_lqg.append(measure(plant, method, w, comfort=comfort,
                                       controller=controller))
            except HalfcarError:
                out_lqg.append(None)
        return out_lqg
    batched = (method in ("cm", "adm") and plant.scenario.conditions is None
               and not any(isinstance(w, GainSpec) for w in weights))
    evs = (evaluate_many(plant, make_designs(plant, method,
                                             [w for w in weights if isinstance(w, Weights)]))
           if batched else [None] * len(weights))
    out: list[TrialMeasures | None] = []
    for w, ev in zip(weights, evs, strict=True):
        if ev is None:
            try:
                out.append(measure(plant, method, w, comfort=comfort))
            except HalfcarError:
                out.append(None)
            continue
        out.append(measures_from_x90(plant, ev.x90, comfort=comfort,
                                     spectral_abscissa=ev.spectral_abscissa, design=ev.design))
    return out


@dataclass(frozen=True)
class MeasureSensitivity:
    """The parts and constraints of one design's :class:`TrialMeasures` and their exact
    derivatives along the ten ``log10`` weights (in
    :data:`~halfcar_tune.model.scenario.TABLE3_VARIABLES` order)."""

    parts: dict[str, tuple[float, ...]]
    """As :attr:`TrialMeasures.parts` (dimensionless)."""
    parts_jacobian: dict[str, NDArray[np.float64]]
    """Per objective, (terms, 10): ``d part / d log10 w`` [per decade], rows as ``parts``."""
    constraints: dict[str, float]
    """As :attr:`TrialMeasures.constraints` (dimensionless)."""
    constraints_jacobian: NDArray[np.float64]
    """(constraints, 10): ``d constraint / d log10 w`` [per decade], rows in the order of
    ``constraints``."""
    evaluations: int = 0
    """Design evaluations made for these derivatives beyond the point's own (forward
    differences: one per direction; 0 for exact ones)."""


def measure_sensitivity(plant: Plant, method: str, weights: Weights, *, comfort: str = "raw",
                        design: Design | None = None, controller: str = "state"
                        ) -> MeasureSensitivity:
    """:func:`measure`'s parts and constraints with their exact Jacobians
    (:func:`~halfcar_tune.compute.sensitivity.x90_sensitivity`): on a scenario with
    operating conditions, every condition's terms in :func:`robust_measures`' order and
    names.

    Parameters
    ----------
    plant : Plant
        The (nominal) plant; with operating conditions, every condition is measured.
    method : {"cm", "adm"}
        The design.
    weights : Weights
        The design weights.
    comfort : {"raw", "wk"}
        The comfort measure, as in :func:`measure`.
    design : Design, optional
        The design of ``method`` and ``weights`` on ``plant``, if made already.
    controller : {"state", "lqg"}
        Only ``state`` has exact derivatives.

    Returns
    -------
    MeasureSensitivity
        Values (equal to :func:`measure`'s to rounding) and derivatives per decade of each
        weight.

    Raises
    ------
    DesignError, EvaluationError
        Where :func:`measure` raises, and where the closed loop's eigenvectors are too
        ill-conditioned for the modal sensitivity (the caller falls back to finite
        differences).
    EvaluationError
        ``controller="lqg"``: the sampled LQG loop has no exact derivatives here (the
        refinement falls back to forward differences).
    """
    if controller != "state":
        raise EvaluationError(f"no exact derivatives of the {controller} controller's "
                              "measures (forward differences instead)")
    robust = plant.scenario.conditions is not None
    if design is None:
        design = _design(plant, method, weights)
    try:
        target: Plant | RobustPlant = prepare_robust(plant) if robust else plant
        s = x90_sensitivity(target, method, weights, design=design, wk=comfort == "wk")
    except np.linalg.LinAlgError as exc:
        raise EvaluationError(f"linear algebra failed: {exc}") from None
    return _sensitivity_of(plant, target, s, design, comfort)


def measure_lqg_sensitivity(plant: Plant, method: str, weights: Weights, *, comfort: str = "raw",
                            step: float = 1e-4, base: TrialMeasures | None = None
                            ) -> MeasureSensitivity:
    """:func:`measure_lqg`'s parts and constraints with their forward-difference Jacobian
    along the ten ``log10`` weights (``step`` [decades]), each perturbed controller measured
    with its disk margin at the frequencies of ``weights``' dips alone and its slowest
    actuator-gain case alone (the least point of the margin's curve is stationary in
    frequency, and the gain stability is the slowest case's: their derivatives to first order
    at a fraction of the cost, 7 ms a point instead of 27 ms on ``paper-sensors``).
    ``base``: :func:`measure_lqg` of ``weights`` if made already.

    Raises
    ------
    DesignError, EvaluationError, ParameterError
        As :func:`measure_lqg`, at the point or a perturbed one.
    """
    if plant.scenario.conditions is not None:
        raise EvaluationError("the LQG gradient at the dips is of one condition: on operating "
                              "conditions the refinement takes forward differences of the "
                              "whole measure")
    sp = sampled_plant(plant, comfort == "wk")
    m1 = base if base is not None else measure_lqg(plant, method, weights, comfort=comfort)

    def at_dips(w: Weights) -> TrialMeasures:
        try:
            ctrl = lqg_controller(plant, method, w, sp)
        except np.linalg.LinAlgError as exc:
            raise EvaluationError(f"linear algebra failed: {exc}") from None
        return measure_lqg_controller(plant, sp, ctrl, comfort=comfort, like=m1)

    m0 = at_dips(weights)
    names = list(m0.constraints)
    c0 = np.array([m0.constraints[n] for n in names])
    cols_p: dict[str, list[NDArray[np.float64]]] = {k: [] for k in m0.parts}
    cols_c: list[NDArray[np.float64]] = []
    values = weights.as_dict()
    for v in TABLE3_VARIABLES:
        m = at_dips(Weights(**{**values, v: values[v] * 10.0 ** step}))
        for k in m0.parts:
            cols_p[k].append((np.array(m.parts[k]) - np.array(m0.parts[k])) / step)
        cols_c.append((np.array([m.constraints[n] for n in names]) - c0) / step)
    return MeasureSensitivity(
        parts=m1.parts, parts_jacobian={k: np.array(v).T for k, v in cols_p.items()},
        constraints={n: m1.constraints[n] for n in names},
        constraints_jacobian=np.array(cols_c).T, evaluations=len(TABLE3_VARIABLES))


def measure_gain_sensitivity(plant: Plant, design: Design, directions: NDArray[np.float64],
                             *, comfort: str = "raw") -> MeasureSensitivity:
    """:func:`measure_design`'s parts and constraints of a gain searched directly
    (``design``, such as :func:`~halfcar_tune.compute.design.gain_design`'s) with their
    exact Jacobians along the gain ``directions`` (d, 2, 12) [N per state unit per unit of
    each coordinate]
    (:func:`~halfcar_tune.compute.sensitivity.x90_gain_sensitivity`): the columns of the
    Jacobians are the directions.

    Raises
    ------
    EvaluationError
        A closed loop is unstable, its eigenvectors are too ill-conditioned for the modal
        sensitivity, or a covariance is not finite (the caller falls back to finite
        differences).
    """
    robust = plant.scenario.conditions is not None
    try:
        target: Plant | RobustPlant = prepare_robust(plant) if robust else plant
        s = x90_gain_sensitivity(target, design, directions, wk=comfort == "wk")
    except np.linalg.LinAlgError as exc:
        raise EvaluationError(f"linear algebra failed: {exc}") from None
    return _sensitivity_of(plant, target, s, design, comfort)


def _sensitivity_of(plant: Plant, target: Plant | RobustPlant, s: X90Sensitivity,
                    design: Design, comfort: str) -> MeasureSensitivity:
    """The parts and constraints of :func:`measure_design` and their Jacobians from the x90
    sensitivity ``s`` of ``design`` (along ``s.gain_jacobian``'s directions)."""
    robust = isinstance(target, RobustPlant)
    plants = target.plants if isinstance(target, RobustPlant) else (plant,)
    index = {v: j for j, v in enumerate(VARIABLES)}
    parts: dict[str, list[float]] = {k: [] for k in OBJECTIVES}
    part_rows: dict[str, list[NDArray[np.float64]]] = {k: [] for k in OBJECTIVES}
    constraints: dict[str, float] = {}
    cons_rows: list[NDArray[np.float64]] = []
    for c, (name, p) in enumerate(zip(s.names, plants, strict=True)):
        x90, jac = s.x90[c], s.jacobian[c]
        spec, limits = _terms(p, comfort)
        for k in OBJECTIVES:
            for v, scale in spec[k]:
                parts[k].append(float(x90[index[v]]) / scale)
                part_rows[k].append(jac[index[v]] / scale)
        prefix = f"{name}:" if robust else ""
        for cname, v, limit in limits:
            constraints[prefix + cname] = float(x90[index[v]]) / limit - 1.0
            cons_rows.append(jac[index[v]] / limit)
        # the gain's own constraints, on this condition's plant (the design's own: c == 0)
        values, rows = _gain_constraints_jacobian(p, design, s.gain_jacobian, c == 0)
        if c == 0 and p.scenario.robustness.any:  # as measures_from_x90: the nominal car's
            rvalues, rrows = state_robust_jacobian(p, design.K, s.gain_jacobian)
            values = {**values, **rvalues}
            rows = [*rows, *rrows]
        for cname, value in values.items():
            constraints[prefix + cname] = value
        cons_rows += rows
    return MeasureSensitivity(
        parts={k: tuple(v) for k, v in parts.items()},
        parts_jacobian={k: np.array(v) for k, v in part_rows.items()},
        constraints=constraints, constraints_jacobian=np.array(cons_rows))
