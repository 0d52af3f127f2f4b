"""The front a study offers, verified in time domain: only designs that pass are offered.

After a search, :func:`verify_front` simulates the designs of the feasible Pareto front with
the car's nonlinearities (:func:`~halfcar_tune.study.verification.verify.verify_design`,
with the short settings :data:`FRONT_SETTINGS`), and records each verdict in the study
attribute ``verify:<trial number>`` = ``{"passes": bool, "reasons": [str, ...], "basis": str}``,
where ``basis`` (:func:`verdict_basis`) is a digest of the study's stored model (its car and
its hardware, :func:`~halfcar_tune.study.store.fingerprint.model_identity`), of the pass rule
and of the settings: a verdict of another basis (made on other hardware, under another rule,
or by a version that recorded no basis) is not read, its trial counts as not verified. A design
that fails leaves the front, so designs it dominated may join it; those are verified in turn,
until every design of the front of the designs not failed has passed. The tables
(:func:`~halfcar_tune.study.tables.results.trials_frame`) then count a failed design as not
feasible and say why, so the summary's best designs and ``pareto.csv`` are designs that pass.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import optuna

from halfcar_tune.compute.evaluate import Plant, make_design
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.errors import HalfcarError
from halfcar_tune.study.problem.design_spec import DesignSpec, trial_spec
from halfcar_tune.study.problem.front import is_feasible, pareto_mask
from halfcar_tune.study.store.fingerprint import digest, records_hardware
from halfcar_tune.study.verification.verify import VerifySettings

__all__ = [
    "FRONT_RETRY_REALISATIONS",
    "FRONT_SETTINGS",
    "VERDICT_RULE",
    "VERIFY_PREFIX",
    "FrontVerification",
    "Verdict",
    "read_verdicts",
    "verdict_basis",
    "verify_front",
]

VERIFY_PREFIX = "verify:"
"""Study attribute prefix of a trial's verdict (``verify:<trial number>``)."""

FRONT_SETTINGS = VerifySettings(realisations=4, duration=30.0, model_draws=20)
"""The verification of each front design: four seeded roads of 30 s after the start-up,
every default road event (docs/verification.md), and the cars within the tolerances (the six
actuator-gain corners and 20 seeded model draws on the exact linear loop;
docs/robust-loop.md). A design passes only when each Table 3 x90
is below its limit with 95 % confidence (or, where the loop stayed linear, its exact linear
x90 is); one left undecided by these four roads is simulated again on
:data:`FRONT_RETRY_REALISATIONS` fresh ones, and that verdict stands (still undecided: not a
pass). ``halfcar-tune verify`` runs the full-length check of one design."""
FRONT_RETRY_REALISATIONS = 16
"""Realisations of the second look at a design the first left undecided (the 95 % half-width
shrinks about 2.6 x against four)."""


VERDICT_RULE = 3
"""Version of the pass rule and of the front's settings; part of every verdict's basis, so a
verdict made under an older rule is made again. 2: a design passes only when each Table 3
x90 is below its limit with 95 % confidence (issue 26); 3: and it passes on every car within
the tolerances (issue 28)."""


def verdict_basis(identity: Any) -> str | None:
    """The basis a verdict of a study with the stored model ``identity`` must carry to be read:
    a digest of the identity (with its hardware), :data:`VERDICT_RULE` and
    :data:`FRONT_SETTINGS`; None for an identity that records no hardware (no verdict of
    such a study is read)."""
    if not records_hardware(identity):
        return None
    return digest({"model": identity, "rule": VERDICT_RULE, "settings": FRONT_SETTINGS.changed(),
                   "retry": FRONT_RETRY_REALISATIONS})


@dataclass(frozen=True)
class Verdict:
    """A trial's time-domain verdict."""

    passes: bool
    reasons: tuple[str, ...]
    """What failed (empty when it passes)."""


@dataclass(frozen=True)
class FrontVerification:
    """What :func:`verify_front` did."""

    verified: int
    """Designs simulated in this call."""
    passed: int
    """Of those, how many passed."""
    failed: tuple[tuple[int, tuple[str, ...]], ...]
    """``(trial number, reasons)`` of each design that failed in this call."""
    front: int
    """Designs on the front of the verified designs after it."""


def _valid_verdict(value: Any, basis: str | None) -> Verdict | None:
    if not isinstance(value, dict) or not isinstance(value.get("passes"), bool):
        return None
    if basis is None or value.get("basis") != basis:
        return None
    reasons = value.get("reasons", [])
    if not isinstance(reasons, list) or not all(isinstance(r, str) for r in reasons):
        return None
    return Verdict(passes=value["passes"], reasons=tuple(reasons))


def read_verdicts(attrs: Mapping[str, Any]) -> dict[int, Verdict]:
    """The verdicts stored in a study's user attributes, by trial number (a malformed entry,
    or one whose basis is not :func:`verdict_basis` of the stored model, is ignored: its
    trial counts as not verified)."""
    basis = verdict_basis(attrs.get("model"))
    out: dict[int, Verdict] = {}
    for key, value in attrs.items():
        if key.startswith(VERIFY_PREFIX) and key[len(VERIFY_PREFIX):].isdigit():
            v = _valid_verdict(value, basis)
            if v is not None:
                out[int(key[len(VERIFY_PREFIX):])] = v
    return out


def verify_front(study: optuna.Study, plant: Plant, method: str, *, seed: int,
                 on_design: Callable[[int, Verdict], None] | None = None,
                 controller: str = "state") -> FrontVerification:
    """Verify the study's feasible front until every design on it has passed.

    Parameters
    ----------
    study : optuna.Study
        A three-objective study (comfort, handling, force) of ``plant``.
    plant : Plant
        The prepared (nominal) scenario the designs are made and simulated on.
    method : {"cm", "adm"}
        The design method of the study.
    seed : int
        Seed of the road realisations (each design gets its own stream from it).
    on_design : callable, optional
        Called with each trial number and its verdict as it is verified.
    controller : {"state", "lqg"}
        The study's designs: continuous state-feedback gains
        (:func:`~halfcar_tune.study.verification.verify.verify_design`), or the sampled LQG
        controllers of the scenario's sensors, run as on the car
        (:func:`~halfcar_tune.study.verification.verify.verify_controller`).
    """
    from halfcar_tune.study.verification.verify import verify_controller, verify_design

    def once(w: DesignSpec, rng: np.random.Generator, label: str,
             settings: VerifySettings) -> Any:
        if isinstance(w, GainSpec) and w.controller == "state":
            return verify_design(plant, w.K, rng=rng, label=label, settings=settings)
        if controller == "lqg" or isinstance(w, GainSpec):
            from halfcar_tune.study.problem.objectives import (
                lqg_controller,
                sampled_plant,
                speed_schedule,
            )

            sp = sampled_plant(plant)
            ctrl = lqg_controller(plant, method, w, sp)
            return verify_controller(plant, ctrl, sp, rng=rng, label=label,
                                     schedule=speed_schedule(plant, method, w),
                                     settings=settings)
        assert not isinstance(w, GainSpec)
        return verify_design(plant, make_design(plant, method, w).K, rng=rng, label=label,
                             settings=settings)

    def check(w: DesignSpec, number: int, label: str) -> Verdict:
        r = once(w, np.random.default_rng([seed, number]), label, FRONT_SETTINGS)
        undecided = tuple(getattr(r, "undecided", ()))
        if not r.passes and undecided and len(undecided) == len(r.reasons):
            # only undecided limits: a second look on more, fresh roads decides
            more = replace(FRONT_SETTINGS, realisations=FRONT_RETRY_REALISATIONS)
            r = once(w, np.random.default_rng([seed, number, 1]), label, more)
        return Verdict(passes=r.passes, reasons=tuple(r.reasons))

    trials = [t for t in study.get_trials(deepcopy=False) if is_feasible(t)
              and t.values is not None and len(t.values) == 3]
    basis = verdict_basis(study.user_attrs.get("model"))
    verdicts = read_verdicts(study.user_attrs)
    done: list[tuple[int, Verdict]] = []
    while True:
        cand = [t for t in trials if not (t.number in verdicts and not verdicts[t.number].passes)]
        if not cand:
            break
        mask = pareto_mask(np.array([t.values for t in cand]))
        todo = [t for t, on in zip(cand, mask, strict=True) if on and t.number not in verdicts]
        if not todo:
            break
        for t in todo:
            try:
                verdict = check(trial_spec(t), t.number, f"trial {t.number}")
            except HalfcarError as exc:
                verdict = Verdict(passes=False, reasons=(" ".join(str(exc).split()),))
            verdicts[t.number] = verdict
            study.set_user_attr(f"{VERIFY_PREFIX}{t.number}",
                                {"passes": verdict.passes, "reasons": list(verdict.reasons),
                                 "basis": basis})
            done.append((t.number, verdict))
            if on_design is not None:
                on_design(t.number, verdict)
    passing = [t for t in trials if t.number in verdicts and verdicts[t.number].passes]
    front = int(pareto_mask(np.array([t.values for t in passing])).sum()) if passing else 0
    return FrontVerification(
        verified=len(done), passed=sum(v.passes for _, v in done),
        failed=tuple((n, v.reasons) for n, v in done if not v.passes), front=front)
