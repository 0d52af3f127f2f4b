"""One gain on every operating condition: exact x90 on each condition's own plant.

The controller a car carries is designed once, on the nominal model (:func:`make_design` on
the nominal :class:`~halfcar_tune.compute.evaluate.Plant`), and the same gain ``K`` of
``u = -K x`` then meets every condition of the scenario's
:class:`~halfcar_tune.model.conditions.ConditionSet`: its own masses (so its own ``A`` and
``B``), speed (so its own road filter pole, noise intensity and rear-wheel delay
``(b1 + b2) / V``) and road roughness. The x90 of each condition is the stationary
covariance of that closed loop (:func:`~halfcar_tune.compute.evaluate.covariance_x90`), the
same computation as a nominal evaluation, so a robust evaluation on ``k`` conditions costs
one design and ``k`` covariances (a nominal one: one design and one covariance).

Every condition's plant is built once (:func:`prepare_robust`, cached) after the nominal one
is calibrated: a condition inherits the nominal's calibrated ``gd_n0`` unless it overrides it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES, build_augmented
from halfcar_tune.compute.design import Design
from halfcar_tune.compute.evaluate import Plant, covariance_x90, make_design, prepare
from halfcar_tune.errors import EvaluationError, ParameterError, ScenarioError
from halfcar_tune.model.conditions import Condition
from halfcar_tune.model.scenario import Scenario, Weights, load_scenario
from halfcar_tune.model.vehicle import build_half_car

__all__ = [
    "RobustEvaluation",
    "RobustPlant",
    "condition_plant",
    "evaluate_gain_robust",
    "evaluate_robust",
    "evaluate_robust_design",
    "prepare_robust",
]


@dataclass(frozen=True, eq=False)
class RobustPlant:
    """Every condition of a robust scenario made ready for evaluation, the nominal first."""

    nominal: Plant
    """The nominal (calibrated) plant: the one every design is made on."""
    names: tuple[str, ...]
    """Condition names, the nominal first."""
    plants: tuple[Plant, ...]
    """One plant per condition, in the order of :attr:`names`; ``plants[0]`` is
    :attr:`nominal`. Each condition's plant has its own scenario (named
    ``<scenario>:<condition>``, no calibration, no conditions)."""

    def __len__(self) -> int:
        return len(self.plants)

    def plant(self, name: str) -> Plant:
        """The plant of condition ``name``."""
        return self.plants[self.names.index(name)]


@dataclass(frozen=True)
class RobustEvaluation:
    """x90 of every response of one design on every condition."""

    design: Design
    """The design, made on the nominal plant."""
    names: tuple[str, ...]
    """Condition names, the nominal first."""
    x90: tuple[Mapping[str, float], ...]
    """Per condition (in the order of :attr:`names`): 90 % bounds keyed by
    :data:`~halfcar_tune.compute.augmented.VARIABLES` [SI units]."""
    spectral_abscissae: tuple[float, ...]
    """Per condition: the largest real part of the closed-loop plant eigenvalues [1/s]."""

    @property
    def by_condition(self) -> dict[str, Mapping[str, float]]:
        """``condition -> variable -> x90`` [SI units]."""
        return dict(zip(self.names, self.x90, strict=True))

    def worst(self, variable: str) -> tuple[float, str]:
        """The largest x90 of ``variable`` over the conditions [SI unit] and its condition
        (the first of equal ones)."""
        values = [x[variable] for x in self.x90]
        i = int(np.argmax(values))
        return values[i], self.names[i]

    @property
    def worst_x90(self) -> dict[str, float]:
        """Per variable, its largest x90 over the conditions [SI units]."""
        return {v: self.worst(v)[0] for v in VARIABLES}

    @property
    def worst_condition(self) -> dict[str, str]:
        """Per variable, the condition of its largest x90."""
        return {v: self.worst(v)[1] for v in VARIABLES}

    @property
    def spectral_abscissa(self) -> float:
        """The largest spectral abscissa over the conditions [1/s]."""
        return max(self.spectral_abscissae)


def condition_plant(nominal: Plant, condition: Condition) -> Plant:
    """The plant of ``condition``: the nominal calibrated vehicle and road with the
    condition's overrides, augmented with the nominal's Pade order.

    Raises
    ------
    ScenarioError
        An override is invalid on the calibrated model (the message names the condition and
        the field).
    """
    s = nominal.scenario
    try:
        vehicle, road = condition.apply(s.vehicle, s.road)
        car = build_half_car(vehicle)
    except ParameterError as exc:
        where = f"{s.source}: " if s.source else ""
        raise ScenarioError(f"{where}{exc}") from None
    delay = nominal.aug.blocks["delay"]
    aug = build_augmented(car, road, pade_order=delay.stop - delay.start)
    scenario = replace(s, name=f"{s.name}:{condition.name}", vehicle=vehicle, road=road,
                       calibration=None, conditions=None, description=condition.description)
    return Plant(scenario, car, aug, None)


@lru_cache(maxsize=8)
def _prepare_robust(nominal: Plant) -> RobustPlant:
    conds = nominal.scenario.conditions
    if conds is None:
        return RobustPlant(nominal, ("nominal",), (nominal,))
    plants = (nominal, *(condition_plant(nominal, c) for c in conds.conditions[1:]))
    return RobustPlant(nominal, conds.names, plants)


def prepare_robust(scenario: str | Scenario | Plant = "paper") -> RobustPlant:
    """Every condition's plant of a scenario (by name, path, object or prepared nominal
    plant), built once and cached. A scenario without conditions gives a one-condition set
    named ``nominal``."""
    nominal = scenario if isinstance(scenario, Plant) else prepare(scenario)
    return _prepare_robust(nominal)


def evaluate_gain_robust(
    rp: RobustPlant, K: NDArray[np.float64], *,
    nominal_eig: tuple[NDArray[np.complex128], NDArray[np.complex128]] | None = None,
    design: Design | None = None,
) -> RobustEvaluation:
    """x90 of ``u = -K x`` on every condition.

    Parameters
    ----------
    rp : RobustPlant
        The conditions.
    K : ndarray (2, 12)
        State-feedback gain [N per state unit].
    nominal_eig : (eigenvalues, eigenvectors) of the nominal ``A - B K``, optional
        Reused for the nominal condition if given (a design has them).
    design : Design, optional
        Recorded in the result.

    Raises
    ------
    EvaluationError
        The loop is unstable on a condition (or its covariance is not finite); the message
        begins ``condition '<name>':``.
    """
    n = rp.nominal.aug.n_plant
    x90s: list[Mapping[str, float]] = []
    abscissae: list[float] = []
    for i, (name, p) in enumerate(zip(rp.names, rp.plants, strict=True)):
        eig = nominal_eig if i == 0 and nominal_eig is not None else np.linalg.eig(
            p.aug.A[:n, :n] - p.aug.B[:n] @ K)
        sa = float(np.max(eig[0].real))
        if not sa < 0:
            raise EvaluationError(f"condition {name!r}: the closed loop is unstable "
                                  f"(spectral abscissa {sa:.3g} 1/s)")
        try:
            x = covariance_x90(p.aug, K, eig=eig)
        except EvaluationError as exc:
            raise EvaluationError(f"condition {name!r}: {exc}") from None
        x90s.append(dict(zip(VARIABLES, map(float, x), strict=True)))
        abscissae.append(sa)
    if design is None:
        design = Design("gain", np.asarray(K, dtype=float), None, None, *(
            nominal_eig if nominal_eig is not None else np.linalg.eig(
                rp.nominal.aug.A[:n, :n] - rp.nominal.aug.B[:n] @ K)))
    return RobustEvaluation(design, rp.names, tuple(x90s), tuple(abscissae))


def evaluate_robust_design(rp: RobustPlant, d: Design) -> RobustEvaluation:
    """x90 of every response of a (nominal) design on every condition."""
    return evaluate_gain_robust(rp, d.K, nominal_eig=(d.eigvals, d.eigvecs), design=d)


def evaluate_robust(
    weights: dict[str, float] | Weights | None = None,
    method: str = "adm",
    scenario: str | Scenario = "paper-robust",
) -> RobustEvaluation:
    """The design of ``method`` with ``weights`` on the nominal plant, evaluated on every
    condition (the robust counterpart of :func:`~halfcar_tune.compute.evaluate.evaluate`).

    Parameters
    ----------
    weights : dict or Weights, optional
        Table 5 names; missing keys take the scenario's weights.
    method : {"passive", "cm", "adm"}
        The design.
    scenario : str or Scenario
        A scenario with ``[[conditions]]`` (without, the one condition ``nominal``).
    """
    rp = prepare_robust(load_scenario(scenario))
    base = rp.nominal.scenario.weights
    if weights is None or isinstance(weights, Weights):
        w = weights or base
    else:
        w = Weights.from_mapping(dict(weights), base=base)
    return evaluate_robust_design(rp, make_design(rp.nominal, method, w))
