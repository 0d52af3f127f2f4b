"""Exact x90 of every response from the closed loop's stationary covariance (Eq. 22 and 23).

The road is zero-mean, so ``x90 = lambda90 * sigma`` with ``lambda90 = sqrt(2) erfinv(0.9)
= 1.6449`` (docs/paper-notes.md §11): the bound that ``|x(t)|`` stays below with 90 % probability.
``sigma^2`` is a diagonal entry of ``C X C'`` where ``X`` solves the Lyapunov equation of the
augmented closed loop (:mod:`halfcar_tune.compute.augmented`). Two independent methods
(:mod:`halfcar_tune.compute.independent_x90`) check it: the exact frequency response (true
delay ``e^{-j w tau}``, no Pade) integrated against the road PSD, and the covariance of the
true delay computed exactly from one larger Lyapunov equation and a matrix exponential.

The Pade-10 delay is the one approximation of the fast method. Measured against
:func:`~halfcar_tune.compute.independent_x90.exact_delay_x90` on every corner of the search
box ``[1e-3, 1e3]^10`` and 1000 random points, for the ADM and CM designs of the default
scenario: every response but the actuator forces within 3.3e-4; the forces within 2.3e-3 at
the random points and 1.05e-2 at the worst corner (f2 of the ADM design with ``w_f2 =
1e-3``: a cheap force makes a wide-band actuator, and the Pade phase is wrong above about
20 Hz, where the rear wheel's road then matters). A higher order does not help as realised
here: the partial-fraction residues grow about 15-fold per order and the modal covariance
loses more than the approximant gains from order 12 on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from statistics import NormalDist

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import (
    UNITS,
    VARIABLES,
    Augmented,
    build_augmented,
)
from halfcar_tune.compute.design import CArray, Design, design, design_many
from halfcar_tune.errors import EvaluationError, ParameterError, ScenarioError
from halfcar_tune.model.scenario import REFERENCE_SPEED, Scenario, Weights, load_scenario
from halfcar_tune.model.vehicle import HalfCar, VehicleParams, build_half_car

__all__ = [
    "LAMBDA90",
    "Evaluation",
    "Plant",
    "Rescaling",
    "covariance_x90",
    "evaluate",
    "evaluate_design",
    "evaluate_many",
    "make_design",
    "make_designs",
    "prepare",
]

LAMBDA90: float = NormalDist().inv_cdf(0.95)
"""``sqrt(2) erfinv(0.9)``: a zero-mean Gaussian stays within ``+-LAMBDA90 sigma`` 90 % of
the time, Eq. (22)."""


@dataclass(frozen=True)
class Rescaling:
    """What a scenario's ``[calibration]`` did to its road roughness."""

    variable: str
    """The response calibrated (one of :data:`~halfcar_tune.compute.augmented.VARIABLES`)."""
    target: float
    """Its passive x90 after the rescaling, the calibration's ``x90`` [SI unit of it]."""
    passive_x90: float
    """Its passive x90 on the road as written in the scenario [SI unit of it]."""
    gd_n0_before: float
    """``Gd(n0)`` as written in the scenario [m^3]."""
    gd_n0_after: float
    """``Gd(n0)`` used, ``gd_n0_before (target / passive_x90)^2`` [m^3]."""
    reference: str = "paper"
    """The car the passive x90 is computed on (``calibration.reference``): ``paper``, the
    paper's car at :data:`~halfcar_tune.model.scenario.REFERENCE_SPEED`, or ``scenario``,
    the scenario's own car and speed."""
    differs: bool = False
    """The reference is the paper's car, and the scenario's car or speed is another one
    (which is then evaluated on the paper car's calibrated road)."""


@dataclass(frozen=True, eq=False)
class Plant:
    """A scenario made ready for evaluation: the car, the (calibrated) road, the augmentation."""

    scenario: Scenario
    """The scenario, with ``road.gd_n0`` replaced by its calibrated value if it has one."""
    car: HalfCar
    aug: Augmented
    rescaling: Rescaling | None = None
    """What the scenario's ``[calibration]`` changed, None without one."""


@dataclass(frozen=True)
class Evaluation:
    """x90 of every response of one design."""

    design: Design
    x90: dict[str, float]
    """90 % bounds keyed by :data:`~halfcar_tune.compute.augmented.VARIABLES`, SI units."""

    @property
    def spectral_abscissa(self) -> float:
        """Largest real part of the closed-loop plant eigenvalues [1/s]."""
        return self.design.spectral_abscissa


def _modal_variances(
    aug: Augmented, K: NDArray[np.float64],
    eig: tuple[NDArray[np.complex128], NDArray[np.complex128]],
    Vp_inv: NDArray[np.complex128] | None = None,
) -> NDArray[np.float64] | None:
    """Output variances by block elimination of the Lyapunov equation in modal coordinates.

    The closed loop is a cascade, inputs (road and delay) -> plant -> Wk filters, so in the
    modal coordinates of its three diagonal blocks the state matrix is ``diag(L_i, L_p, L_w)``
    plus a strictly block-lower coupling ``F``, and ``L X + X L^H + F X + X F^H + Q = 0`` is
    solved block by block, entry by entry:
    ``X_ab = -(Q_ab + F_a,a-1 X_a-1,b + X_a,b-1 F_b,b-1^H) / (l_a + conj(l_b))``.
    Only the 12x12 plant block changes with the design; the rest is decomposed once
    (:class:`~halfcar_tune.compute.augmented.ModalData`), and so is every product of it that
    does not involve the plant's modes. The outputs reading the input block (the tyre
    deflections) and those reading the Wk block (the weighted accelerations, which read
    nothing else) are two each, and only their rows are formed; the Wk block's covariance
    enters through its contraction with those two rows (``ModalData.HG_w``). ``Vp_inv``, the
    inverse of the plant's eigenvectors, is computed here when not given. Returns None when
    the plant's eigenvectors are too ill-conditioned to trust (the caller falls back to
    Bartels-Stewart).
    """
    lam_p, Vp = eig
    if Vp_inv is None:
        try:
            Vp_inv = np.asarray(np.linalg.inv(Vp), dtype=complex)
        except np.linalg.LinAlgError:
            return None
    # the eigenvectors have unit norm, so the largest entry of the inverse bounds the
    # condition number within a factor of n
    if np.abs(Vp_inv).max() > 1e7:
        return None
    m = aug.modal
    lam_pc = lam_p.conj()
    neg_lam_p = -lam_p
    F_wpH = Vp.conj().T @ m.H_wp_H  # (H_wp Vp)^H
    FE = Vp_inv @ m.GE_p
    F_pi, e_p = FE[:, :-1], FE[:, -1]
    X_ip = (m.M_ip @ Vp_inv.conj().T) / np.subtract.outer(m.neg_lam_i, lam_pc)
    X_iw = (X_ip @ F_wpH) / m.neg_D_iw
    T = F_pi @ X_ip + np.outer(e_p, (0.5 * aug.W) * e_p.conj())
    X_pp = (T + T.conj().T) / np.subtract.outer(neg_lam_p, lam_pc)
    X_pw = (F_pi @ X_iw + X_pp @ F_wpH) / np.subtract.outer(neg_lam_p, m.conj_lam_w)
    Cp = m.C_p0.copy()
    Cp[aug.force_rows, :] = -K
    C_p = Cp @ Vp
    C_pc = C_p.conj()
    var = m.var_ii + np.einsum("ij,ij->i", C_p @ X_pp, C_pc).real
    var[m.rows_i] += 2.0 * np.einsum("ij,ij->i", m.C_i_rows @ X_ip, C_pc[m.rows_i]).real
    M = (Vp.T @ m.HG_w).reshape(Vp.shape[0], -1, X_pw.shape[1])
    var[m.rows_w] += 2.0 * np.einsum("jrb,jb->r", M, X_pw).real
    return var


def _modal_variances_many(aug: Augmented, K: NDArray[np.float64], lam_p: CArray,
                          Vp: CArray, Vp_inv: CArray) -> tuple[NDArray[np.float64],
                                                               NDArray[np.bool_]]:
    """:func:`_modal_variances` of a stack of designs (leading axis), the same formulas
    broadcast; and which entries passed the conditioning check (the others' rows are
    meaningless)."""
    m = aug.modal
    ok = np.abs(Vp_inv).max(axis=(1, 2)) <= 1e7
    lam_pc = lam_p.conj()
    neg_lam_p = -lam_p
    F_wpH = Vp.conj().transpose(0, 2, 1) @ m.H_wp_H
    FE = Vp_inv @ m.GE_p
    F_pi, e_p = FE[:, :, :-1], FE[:, :, -1]
    X_ip = (m.M_ip @ Vp_inv.conj().transpose(0, 2, 1)) / (m.neg_lam_i[None, :, None]
                                                          - lam_pc[:, None, :])
    X_iw = (X_ip @ F_wpH) / m.neg_D_iw
    T = F_pi @ X_ip + e_p[:, :, None] * ((0.5 * aug.W) * e_p.conj())[:, None, :]
    X_pp = (T + T.conj().transpose(0, 2, 1)) / (neg_lam_p[:, :, None] - lam_pc[:, None, :])
    X_pw = (F_pi @ X_iw + X_pp @ F_wpH) / (neg_lam_p[:, :, None] - m.conj_lam_w[None, None, :])
    Cp = np.broadcast_to(m.C_p0, (K.shape[0], *m.C_p0.shape)).copy()
    Cp[:, aug.force_rows, :] = -K
    C_p = Cp @ Vp
    C_pc = C_p.conj()
    var = m.var_ii + np.einsum("bij,bij->bi", C_p @ X_pp, C_pc).real
    var[:, m.rows_i] += 2.0 * np.einsum("bij,bij->bi", m.C_i_rows @ X_ip,
                                        C_pc[:, m.rows_i]).real
    M = (Vp.transpose(0, 2, 1) @ m.HG_w).reshape(K.shape[0], Vp.shape[1], -1, X_pw.shape[2])
    var[:, m.rows_w] += 2.0 * np.einsum("bjrk,bjk->br", M, X_pw).real
    return var, ok


def evaluate_many(plant: Plant, designs: Sequence[Design | None]) -> list[Evaluation | None]:
    """:func:`evaluate_design` of several designs at once (those of
    :func:`~halfcar_tune.compute.design.design_many`): the same numbers to rounding. None
    where a design is None or lacks the fast path's eigenvector inverse, or where its
    covariance fails a check (evaluate those alone, with :func:`evaluate_design`)."""
    out: list[Evaluation | None] = [None] * len(designs)
    idx: list[int] = []
    ds: list[Design] = []
    invs: list[CArray] = []
    for i, d in enumerate(designs):
        if d is not None and d.eigvecs_inv is not None and d.eigvals.real.max() < 0:
            idx.append(i)
            ds.append(d)
            invs.append(d.eigvecs_inv)
    if not idx:
        return out
    with np.errstate(all="ignore"):  # a failing entry is recomputed alone, which warns
        var, ok = _modal_variances_many(plant.aug, np.stack([d.K for d in ds]),
                                        np.stack([d.eigvals for d in ds]),
                                        np.stack([d.eigvecs for d in ds]), np.stack(invs))
    for i, d, row, good in zip(idx, ds, var.tolist(), ok.tolist(), strict=True):
        if not good:
            continue
        try:
            x90 = _x90_of_variances(row)
        except EvaluationError:
            continue
        out[i] = Evaluation(d, dict(zip(VARIABLES, x90, strict=True)))
    return out


def covariance_x90(
    aug: Augmented,
    K: NDArray[np.float64],
    *,
    eig: tuple[NDArray[np.complex128], NDArray[np.complex128]] | None = None,
    method: str = "modal",
    eigvecs_inv: NDArray[np.complex128] | None = None,
) -> NDArray[np.float64]:
    """x90 of every variable from the stationary covariance of the closed loop.

    Parameters
    ----------
    aug : Augmented
        The augmented plant.
    K : ndarray (2, 12)
        State-feedback gain, ``u = -K x``.
    eig : (eigenvalues, eigenvectors) of ``A - B K``, optional
        Reused from the design if given (eigenvectors of unit norm).
    method : {"modal", "bartels-stewart"}
        ``modal`` (default, fast): block elimination in modal coordinates, falling back to
        ``bartels-stewart`` (:func:`scipy.linalg.solve_continuous_lyapunov`) when the plant's
        eigenvectors are ill-conditioned.
    eigvecs_inv : ndarray (12, 12), optional
        The inverse of ``eig``'s eigenvectors, reused if given (with ``eig`` only).

    Raises
    ------
    EvaluationError
        The closed loop is unstable or the covariance is not finite.
    """
    n = aug.n_plant
    var = None
    if method == "modal":
        if eig is None:
            eig = np.linalg.eig(aug.A[:n, :n] - aug.B[:n] @ K)
            eigvecs_inv = None
        abscissa = float(eig[0].real.max())
        if not abscissa < 0:
            raise EvaluationError(f"the closed loop is unstable (spectral abscissa "
                                  f"{abscissa:.3g})")
        var = _modal_variances(aug, K, eig, eigvecs_inv)
    elif method != "bartels-stewart":
        raise ParameterError(f"unknown covariance method {method!r}")
    if var is None:
        Acl, C = aug.closed_loop(K)
        if np.max(np.linalg.eigvals(Acl).real) >= 0:
            raise EvaluationError("the closed loop is unstable")
        # balance first: the augmented states span 0.4 Hz to 100 Hz and mixed units, and
        # unbalanced Bartels-Stewart loses about four digits here
        _, (t, _) = sla.matrix_balance(Acl, permute=False, separate=True)
        As = Acl / t[:, None] * t[None, :]
        Es = aug.E / t
        try:
            Xs = sla.solve_continuous_lyapunov(As, -aug.W * np.outer(Es, Es))
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise EvaluationError(f"covariance equation failed: {exc}") from None
        Cs = C * t[None, :]
        var = np.einsum("ij,jk,ik->i", Cs, Xs, Cs)
    return np.array(_x90_of_variances(var.tolist()))


def _x90_of_variances(values: list[float]) -> list[float]:
    """``LAMBDA90 sigma`` of each variance [SI unit^2] (rounding below zero read as zero).

    Raises
    ------
    EvaluationError
        A variance is not finite, or is negative beyond rounding (1e-9 of the largest).
    """
    if not math.isfinite(sum(values)) or min(values) < -1e-9 * max(map(abs, values)):
        raise EvaluationError("covariance is not finite and non-negative")
    return [LAMBDA90 * math.sqrt(v) if v > 0.0 else 0.0 for v in values]


def _calibrated(scenario: Scenario, car: HalfCar) -> tuple[Scenario, Rescaling | None]:
    """The scenario with ``Gd(n0)`` scaled so that the passive x90 of the calibration
    variable equals its target (x90 is proportional to ``sqrt(Gd(n0))``), and the record of
    that rescaling (None without a calibration).

    The passive x90 is that of ``calibration.reference``: the paper's car at
    :data:`~halfcar_tune.model.scenario.REFERENCE_SPEED` on the scenario's road shape
    (``paper``, the default: the calibrated ``Gd(n0)`` is then the same for any car and
    speed), or ``car`` at the scenario's speed (``scenario``).

    Raises
    ------
    ScenarioError
        The passive x90 of the variable is zero or not finite, or the scaled ``Gd(n0)`` is
        not a finite positive roughness [m^3]; the message names the scenario file (if any),
        ``calibration`` and the variable.
    """
    cal = scenario.calibration
    if cal is None:
        return scenario, None
    where = f"{scenario.source}: calibration" if scenario.source else "calibration"
    unit = UNITS[cal.variable]
    differs = False
    if cal.reference == "paper":  # the road is the paper car's calibrated road
        reference_road = replace(scenario.road, speed=REFERENCE_SPEED)
        differs = scenario.vehicle != VehicleParams() or scenario.road != reference_road
        if differs:
            car = build_half_car(VehicleParams())
        aug = build_augmented(car, reference_road)
    else:
        aug = build_augmented(car, scenario.road)
    try:
        passive = float(covariance_x90(aug, np.zeros((2, 12)))[VARIABLES.index(cal.variable)])
    except EvaluationError as exc:
        raise ScenarioError(f"{where}: the passive x90 of {cal.variable} cannot be computed: "
                            f"{exc}") from None
    if not (0.0 < passive < math.inf):
        raise ScenarioError(f"{where}: the passive x90 of {cal.variable} is {passive:g}, so no "
                            f"road roughness can give {cal.x90:g} {unit}")
    ratio = cal.x90 / passive
    gd_n0 = scenario.road.gd_n0 * ratio * ratio if ratio < 1e150 else math.inf
    if not (0.0 < gd_n0 < math.inf):
        raise ScenarioError(
            f"{where}: the passive x90 of {cal.variable} is {passive:.4g} {unit}; reaching "
            f"{cal.x90:g} {unit} needs Gd(n0) = {scenario.road.gd_n0:g} x {ratio:.4g}^2 m^3, "
            "not a finite positive roughness"
        )
    try:
        road = replace(scenario.road, gd_n0=gd_n0)
    except ParameterError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    return replace(scenario, road=road), Rescaling(cal.variable, cal.x90, passive,
                                                   scenario.road.gd_n0, gd_n0,
                                                   cal.reference, differs)


@lru_cache(maxsize=16)
def _prepare(scenario: Scenario, pade_order: int) -> Plant:
    car = build_half_car(scenario.vehicle)
    with np.errstate(all="ignore"):  # overflow shows as non-finite matrices, refused below
        try:
            resolved, rescaling = _calibrated(scenario, car)
            aug = build_augmented(car, resolved.road, pade_order=pade_order)
        except np.linalg.LinAlgError:
            aug = None
    if aug is None or not all(np.isfinite(m).all() for m in (car.A, car.B, aug.A, aug.B,
                                                             aug.E)):
        raise ScenarioError(
            f"scenario {scenario.name}: its model matrices are not finite (an extreme value, "
            "such as road.speed = 1e308 or a mass near 0, overflows them)")
    return Plant(resolved, car, aug, rescaling)


def prepare(scenario: str | Scenario = "paper", *, pade_order: int = 10) -> Plant:
    """Load (by name, path or object) and calibrate a scenario, and build its augmented plant.

    Results are cached, so repeated evaluations on one scenario pay this once.
    """
    return _prepare(load_scenario(scenario), pade_order)


def evaluate_design(plant: Plant, d: Design) -> Evaluation:
    """x90 of every response of a design on a prepared plant."""
    aug = plant.aug
    var = None
    if d.eigvecs_inv is not None and d.eigvals.real.max() < 0:  # the fast path's design
        var = _modal_variances(aug, d.K, (d.eigvals, d.eigvecs), d.eigvecs_inv)
    if var is None:
        x90 = covariance_x90(aug, d.K, eig=(d.eigvals, d.eigvecs)).tolist()
    else:
        x90 = _x90_of_variances(var.tolist())
    return Evaluation(d, dict(zip(VARIABLES, x90, strict=True)))


def make_design(plant: Plant, method: str, weights: Weights | None = None, *,
                fast: bool = True) -> Design:
    """The design of ``method`` with ``weights`` (the scenario's if omitted) on ``plant``."""
    s = plant.scenario
    return design(
        plant.car, method=method, weights=weights or s.weights, limits=s.limits,
        velocity_weights=s.velocity_weights, fast=fast,
    )


def make_designs(plant: Plant, method: str, weights: Sequence[Weights]) -> list[Design | None]:
    """The designs of ``method`` (cm or adm) for several weight sets on ``plant`` at once;
    None where the batched fast path gave none (see
    :func:`~halfcar_tune.compute.design.design_many`)."""
    s = plant.scenario
    return design_many(plant.car, method=method, weights=weights, limits=s.limits,
                       velocity_weights=s.velocity_weights)


def evaluate(
    weights: dict[str, float] | Weights | None = None,
    method: str = "adm",
    scenario: str | Scenario = "paper",
) -> dict[str, float]:
    """x90 of every response for one design.

    Parameters
    ----------
    weights : dict or Weights, optional
        Keyed by the Table 5 names (``x, theta, xp1, xp2, xt1, xt2, xp1_acc, xp2_acc, f1,
        f2``); missing keys take the scenario's weights (Table 5 in the bundled scenarios).
    method : {"passive", "cm", "adm"}
        The design.
    scenario : str or Scenario
        A bundled scenario's name (else ``studies/NAME.toml`` of the working directory), a
        path to a TOML file, or a :class:`Scenario`.

    Returns
    -------
    dict
        ``name -> x90`` in SI units (m, rad, m/s^2, N) for every name in
        :data:`~halfcar_tune.compute.augmented.VARIABLES`.
    """
    plant = prepare(scenario)
    if weights is None or isinstance(weights, Weights):
        w = weights or plant.scenario.weights
    else:
        w = Weights.from_mapping(dict(weights), base=plant.scenario.weights)
    return evaluate_design(plant, make_design(plant, method, w)).x90
