"""The paper's own designs as a baseline study: passive, CM and ADM with the Table 5 weights."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.design import METHODS
from halfcar_tune.compute.evaluate import Evaluation, Plant, evaluate_design, make_design, prepare
from halfcar_tune.compute.simulate import SimulationResult, simulate
from halfcar_tune.model.scenario import LIMIT_PRESETS, TABLE3_VARIABLES, Scenario

__all__ = ["PAPER_TABLE4", "BaselineResult", "acceleration_ratios", "run_baseline"]

PAPER_TABLE4: dict[str, dict[str, float]] = {
    "passive": dict(zip(TABLE3_VARIABLES, (
        7.7418e-3, 6.8487e-3, 5.1935e-3, 1.6510e-2, 6.0335e-3, 1.6187e-2,
        1.0745e-1, 2.1751e-1, 0.0, 0.0), strict=True)),
    "cm": dict(zip(TABLE3_VARIABLES, (
        3.4327e-3, 4.8678e-3, 2.9151e-3, 9.0565e-3, 5.9441e-3, 1.6215e-2,
        5.6089e-2, 1.3213e-1, 111.93, 125.66), strict=True)),
    "adm": dict(zip(TABLE3_VARIABLES, (
        4.0220e-3, 5.8281e-3, 2.9559e-3, 9.7812e-3, 5.9433e-3, 1.6395e-2,
        1.6890e-2, 5.9807e-2, 150.86, 111.56), strict=True)),
}
"""The paper's Table 4: 90 % bounds of the passive, CM and ADM designs [SI units]."""



@dataclass(frozen=True)
class BaselineResult:
    """The three designs on one scenario."""

    plant: Plant
    evaluations: dict[str, Evaluation]
    table: pd.DataFrame
    """One row per variable: ours, the limit, the paper's, and the ratios."""
    acceleration_ratios: pd.DataFrame
    """ADM/CM passenger-acceleration ratios under each limits preset, beside the paper's."""
    simulations: dict[str, SimulationResult]
    """Time histories of each design on one seeded road."""


def _ratio(a: float, b: float) -> float:
    return a / b if b and math.isfinite(b) else math.nan


def acceleration_ratios(scenario: Scenario) -> pd.DataFrame:
    """ADM/CM ratios of the passenger-acceleration x90 under every limits preset.

    The acceleration limit enters the ADM design through ``S = w / limit^2``, so the preset
    that reproduces the paper's ratios (0.301 and 0.453, Table 4) is evidence for the
    paper's reading of "0.2% g".
    """
    rows = []
    for preset in LIMIT_PRESETS:
        plant = prepare(scenario.with_limits_preset(preset))
        ev = {m: evaluate_design(plant, make_design(plant, m)).x90 for m in ("cm", "adm")}
        rows.append({
            "preset": preset,
            "acc_limit": plant.scenario.limits.xp1_acc,
            "xp1_acc adm/cm": ev["adm"]["xp1_acc"] / ev["cm"]["xp1_acc"],
            "xp2_acc adm/cm": ev["adm"]["xp2_acc"] / ev["cm"]["xp2_acc"],
        })
    paper = PAPER_TABLE4
    rows.append({
        "preset": "paper Table 4",
        "acc_limit": math.nan,
        "xp1_acc adm/cm": paper["adm"]["xp1_acc"] / paper["cm"]["xp1_acc"],
        "xp2_acc adm/cm": paper["adm"]["xp2_acc"] / paper["cm"]["xp2_acc"],
    })
    return pd.DataFrame(rows)


def run_baseline(
    scenario: str | Scenario = "paper", *, seed: int = 0, duration: float = 60.0
) -> BaselineResult:
    """Evaluate passive, CM and ADM with the scenario's (Table 5) weights.

    Parameters
    ----------
    scenario : str or Scenario
        Scenario name, path or object.
    seed : int
        Seed of the road for the time histories.
    duration : float
        Length of the simulated record [s] (after a 20 s transient).
    """
    plant = prepare(scenario)
    evaluations = {m: evaluate_design(plant, make_design(plant, m)) for m in METHODS}
    limits = plant.scenario.limits.as_dict()
    rows = []
    for v in VARIABLES:
        ours = {m: evaluations[m].x90[v] for m in METHODS}
        paper = {m: PAPER_TABLE4[m].get(v, math.nan) for m in METHODS}
        rows.append({
            "variable": v,
            **ours,
            "limit": limits.get(v, math.nan),
            **{f"paper_{m}": paper[m] for m in METHODS},
            "cm/passive": _ratio(ours["cm"], ours["passive"]),
            "adm/passive": _ratio(ours["adm"], ours["passive"]),
            "adm/cm": _ratio(ours["adm"], ours["cm"]),
            "paper_cm/passive": _ratio(paper["cm"], paper["passive"]),
            "paper_adm/passive": _ratio(paper["adm"], paper["passive"]),
            "paper_adm/cm": _ratio(paper["adm"], paper["cm"]),
        })
    rng = np.random.default_rng(seed)
    road_seed = int(rng.integers(2**63))
    sims = {
        m: simulate(plant, evaluations[m].design, duration=duration,
                    rng=np.random.default_rng(road_seed))
        for m in METHODS
    }
    return BaselineResult(
        plant=plant,
        evaluations=evaluations,
        table=pd.DataFrame(rows),
        acceleration_ratios=acceleration_ratios(plant.scenario),
        simulations=sims,
    )
