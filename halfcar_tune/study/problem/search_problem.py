"""The search problem ``run`` solves, as an object any optimiser can be pointed at.

:class:`SearchProblem` is the weight search of ``halfcar-tune run`` (pareto mode) as a
black box: ten variables, the ``log10`` of the Table 3 weights in the search box ``run``
samples (a scenario's ``[search.bounds]`` included), three objectives to minimise
(``comfort, handling, force``) and the constraints ``run`` stores (``x90 / limit - 1`` per
Table 3 variable, on every condition of a robust scenario; feasible when <= 0). Every design
is measured with the code that measures a trial of ``run``: by default the batched path
:func:`~halfcar_tune.study.problem.objectives.measure_many` (one design and evaluation for a whole
population, about 0.6 of the time per design), which agrees with the stored values to about
1e-10 relative (its Riccati and modal sums are rounded in another order: measured 7e-11 at
most over 500 random designs); with ``batched=False``, ``run``'s own per-trial call
:func:`~halfcar_tune.study.problem.objectives.measure`, whose values are the stored ones to the last
bit.

A design that cannot be computed (a failed Riccati, an unstable loop, a non-finite
objective: a FAIL trial of ``run``) gets ``inf`` objectives and ``inf`` constraints.

:meth:`SearchProblem.to_pymoo` wraps it as a pymoo ``Problem`` (pymoo is imported there).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from optuna.distributions import FloatDistribution

from halfcar_tune.compute.evaluate import Plant, prepare
from halfcar_tune.errors import HalfcarError, ParameterError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Scenario, Weights, load_scenario
from halfcar_tune.study.problem.config import COMFORTS, METHODS, SearchConfig, default_study_name
from halfcar_tune.study.problem.objectives import OBJECTIVES, TrialMeasures, measure, measure_many

__all__ = ["SearchProblem", "problem"]


class SearchProblem:
    """The weight search of ``run`` (pareto mode) on one scenario, method and comfort measure.

    Parameters
    ----------
    scenario : str or Scenario
        Scenario name, path or object (as :func:`~halfcar_tune.study.engine.search.tune`).
    method : {"adm", "cm"}
        Design method.
    comfort : {"raw", "wk"}
        Passenger-acceleration measure: plain or ISO 2631-1 Wk-weighted.
    batched : bool
        Measure the designs of one :meth:`evaluate` call together
        (:func:`~halfcar_tune.study.problem.objectives.measure_many`: the stored values to about
        1e-10 relative) or one by one as ``run`` does
        (:func:`~halfcar_tune.study.problem.objectives.measure`: the stored values exactly).

    Attributes
    ----------
    names : tuple of str
        The weights, one per variable (:data:`~halfcar_tune.model.scenario.TABLE3_VARIABLES`).
    xl, xu : ndarray
        Lower and upper bounds of the variables, ``log10`` of the weights [decades]: the box
        ``run`` samples (the scenario's ``[search.bounds]``, else 1e-3 to 1e3).
    n_var, n_obj, n_constr : int
        Variables (10), objectives (3: ``comfort, handling, force``) and constraints (10 per
        operating condition).
    objectives : tuple of str
        ``("comfort", "handling", "force")``.
    constraint_names : tuple of str
        The names ``run`` stores the constraints under, in the columns' order of ``G``.
    evaluations : int
        Designs evaluated so far (rows passed to :meth:`evaluate`).

    Raises
    ------
    ParameterError
        An unknown method or comfort measure.
    ScenarioError
        The scenario cannot be loaded.
    """

    def __init__(self, scenario: str | Scenario = "paper", method: str = "adm",
                 comfort: str = "raw", *, batched: bool = True) -> None:
        if method not in METHODS:
            raise ParameterError(f"method: unknown value {method!r} (known: "
                                 f"{', '.join(METHODS)})")
        if comfort not in COMFORTS:
            raise ParameterError(f"comfort: unknown value {comfort!r} (known: "
                                 f"{', '.join(COMFORTS)})")
        s = load_scenario(scenario)
        config = SearchConfig(  # the box exactly as tune() and the CLI's run build it
            scenario=s, method=method, comfort=comfort,
            study_name=default_study_name(s.name, method, "pareto", comfort),
            bounds={name: (lo, hi) for name, lo, hi in s.search_bounds})
        self.scenario: Scenario = s
        self.method = method
        self.comfort = comfort
        self.batched = batched
        self.config = config
        self.plant: Plant = prepare(s)
        self.distributions = config.distributions
        """The distributions of the study ``run`` makes (``w_<name>``, log-uniform)."""
        lows, highs = [], []
        for name in TABLE3_VARIABLES:
            d = self.distributions[f"w_{name}"]
            assert isinstance(d, FloatDistribution)
            lows.append(math.log10(d.low))
            highs.append(math.log10(d.high))
        self.names: tuple[str, ...] = TABLE3_VARIABLES
        self.xl: NDArray[np.float64] = np.array(lows)
        self.xu: NDArray[np.float64] = np.array(highs)
        self.objectives: tuple[str, ...] = OBJECTIVES
        # the names the measures give (Table 3, the buildability limits that are set, every
        # condition's on a robust scenario), in their order: learnt from one design
        m = measure_many(self.plant, method, [s.weights], comfort=comfort)[0]
        if m is None:
            raise ParameterError(f"scenario {s.name!r}: its own weights cannot be "
                                 "designed, so its constraints cannot be named")
        self.constraint_names: tuple[str, ...] = tuple(m.constraints)
        self.evaluations = 0

    @property
    def n_var(self) -> int:
        return len(self.names)

    @property
    def n_obj(self) -> int:
        return len(self.objectives)

    @property
    def n_constr(self) -> int:
        return len(self.constraint_names)

    def weights(self, x: ArrayLike) -> Weights:
        """The weights of one design ``x`` (``log10`` of each weight, in :attr:`names`'
        order)."""
        row = np.asarray(x, dtype=float).reshape(-1)
        if row.shape != (self.n_var,):
            raise ParameterError(f"a design has {self.n_var} variables, got {row.size}")
        return Weights(**{n: float(10.0 ** v) for n, v in zip(self.names, row, strict=True)})

    def _rows(self, X: ArrayLike, what: str) -> NDArray[np.float64]:
        arr = np.asarray(X, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != self.n_var:
            raise ParameterError(f"{what} must be (designs, {self.n_var}), got shape "
                                 f"{arr.shape}")
        return arr

    def measures(self, X: ArrayLike) -> list[TrialMeasures | None]:
        """The full measures of each design (row of ``log10`` weights) of ``X``; None where
        ``run`` would store a FAIL trial. Counts in :attr:`evaluations`."""
        return self._measure([self.weights(row) for row in self._rows(X, "X")])

    def _measure(self, weights: list[Weights]) -> list[TrialMeasures | None]:
        self.evaluations += len(weights)
        if self.batched:
            out = measure_many(self.plant, self.method, weights, comfort=self.comfort)
        else:
            out = [self._one(w) for w in weights]
        return [m if m is not None and all(math.isfinite(v) for v in m.values("pareto"))
                else None for m in out]

    def _one(self, w: Weights) -> TrialMeasures | None:
        """``run``'s measure of one trial; None where it stores a FAIL trial."""
        try:
            return measure(self.plant, self.method, w, comfort=self.comfort)
        except HalfcarError:
            return None

    def _arrays(self, ms: list[TrialMeasures | None]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        F = np.full((len(ms), self.n_obj), np.inf)
        G = np.full((len(ms), self.n_constr), np.inf)
        for i, m in enumerate(ms):
            if m is None:
                continue
            F[i] = m.values("pareto")
            G[i] = [m.constraints[c] for c in self.constraint_names]
        return F, G

    def evaluate(self, X: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Objectives and constraints of several designs.

        Parameters
        ----------
        X : array_like, shape (designs, n_var)
            Each row a design: ``log10`` of each weight, in :attr:`names`' order. Rows
            outside ``[xl, xu]`` are evaluated all the same. (``10 ** log10(w)`` is not
            always ``w`` to the last bit, and near the edges of the box the objectives
            amplify that to some 5e-12 relative: :meth:`evaluate_weights` takes the
            weights themselves.)

        Returns
        -------
        F : ndarray, shape (designs, 3)
            ``comfort, handling, force`` (dimensionless, minimised); ``inf`` for a design
            that cannot be computed.
        G : ndarray, shape (designs, n_constr)
            ``x90 / limit - 1`` per constraint (dimensionless; feasible when <= 0), in
            :attr:`constraint_names`' order; ``inf`` for a design that cannot be computed.

        Raises
        ------
        ParameterError
            ``X`` is not two-dimensional with ``n_var`` columns.
        """
        return self._arrays(self.measures(X))

    def evaluate_weights(self, W: ArrayLike
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`evaluate` of designs given by their weights ``W`` (rows, in :attr:`names`'
        order, dimensionless; the ``w_<name>`` parameters of a stored trial), not their
        ``log10``.

        Raises
        ------
        ParameterError
            ``W`` is not two-dimensional with ``n_var`` columns.
        """
        rows = self._rows(W, "W")
        return self._arrays(self._measure(
            [Weights(**dict(zip(self.names, row.tolist(), strict=True))) for row in rows]))

    def to_pymoo(self) -> Any:
        """This problem as a pymoo ``Problem`` (vectorised: one :meth:`evaluate` per
        population; ``out["G"]`` the constraints, feasible when <= 0).

        Raises
        ------
        ImportError
            pymoo is not installed (``pip install 'halfcar-tune[dev]'`` or
            ``pip install pymoo``).
        """
        try:
            from pymoo.core.problem import Problem
        except ImportError as exc:
            raise ImportError("to_pymoo needs pymoo (pip install 'pymoo>=0.6')") from exc
        inner = self

        class _PymooProblem(Problem):
            def __init__(self) -> None:
                super().__init__(n_var=inner.n_var, n_obj=inner.n_obj,
                                 n_ieq_constr=inner.n_constr, xl=inner.xl.copy(),
                                 xu=inner.xu.copy())
                self.search_problem = inner

            def _evaluate(self, x: NDArray[np.float64], out: dict[str, Any], *args: Any,
                          **kwargs: Any) -> None:
                out["F"], out["G"] = inner.evaluate(x)

        return _PymooProblem()

    def __repr__(self) -> str:
        return (f"SearchProblem(scenario={self.scenario.name!r}, method={self.method!r}, "
                f"comfort={self.comfort!r}, batched={self.batched}, n_var={self.n_var}, "
                f"n_obj={self.n_obj}, n_constr={self.n_constr})")


def problem(scenario: str | Scenario = "paper", method: str = "adm", comfort: str = "raw", *,
            batched: bool = True) -> SearchProblem:
    """The search problem ``run`` solves, as a black box (:class:`SearchProblem`).

    Parameters
    ----------
    scenario : str or Scenario
        Scenario name, path or object.
    method : {"adm", "cm"}
        Design method.
    comfort : {"raw", "wk"}
        Passenger-acceleration measure.
    batched : bool
        Measure each call's designs together (the stored values to about 1e-10 relative)
        or one by one as ``run`` does (exactly), see :class:`SearchProblem`.

    Returns
    -------
    SearchProblem
        With ``n_var, xl, xu, names, n_obj, n_constr``, ``evaluate(X) -> (F, G)`` and
        ``to_pymoo()``.
    """
    return SearchProblem(scenario, method, comfort, batched=batched)
