"""Weights files: a design's full LQR weighting (``Q, R, N``) and its gain, as JSON.

A gain design of the search (:mod:`~halfcar_tune.study.engine.gain_refine`) has no ten
Bryson weights; its weights are the matched weighting of its gain
(:func:`~halfcar_tune.compute.weighting.matched_weights`: ``Q = K'RK``, ``N = K'R``), too
long for a command line. ``run`` writes one file per such design, ``weights/trial-<n>.json``
beside ``trials.csv``, and ``evaluate``, ``verify`` and ``controller`` take it back with
``--weights-file``. A file may also hold a weighting of the user's own: ``Q``, ``R`` and
``N`` without ``K`` (the design is then the LQR gain of that weighting).

Every number read is checked: shapes, finiteness, ``R`` positive definite, and where ``K``
and ``Q, N`` are both given, that the weighting's LQR gain is ``K`` (to
:data:`GAIN_TOLERANCE`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_tune.compute.weighting import GainSpec, MatrixWeights, weights_design
from halfcar_tune.errors import DesignError, ParameterError
from halfcar_tune.model.vehicle import STATES, HalfCar
from halfcar_tune.output.files import write_atomic

__all__ = ["FORMAT", "GAIN_TOLERANCE", "read_weights_file", "weights_record",
           "write_weights_file"]

FORMAT = "halfcar-tune weighting 1"
"""The ``format`` entry of a weights file."""
GAIN_TOLERANCE = 1e-6
"""Largest relative difference between a file's ``K`` and its weighting's LQR gain."""
FORCES = ("f1", "f2")


LQG_ABOUT = ("the regulator gain K of a sampled LQG controller, u[k] = -K E[x[k+d] | y[0..k]] "
             "over the regulated state (the plant's states, then the actuator forces where "
             "the scenario has an actuator lag), at the scenario's [sensors] rate and delay, "
             "with its Kalman filter and [lqg] structure (recovery, washout, travel "
             "stiffness) around it; Q = K'RK and N = K'R are the matched weighting of the "
             "sampled problem sum x'Qx + 2x'Nu + u'Ru, whose gain is K")
"""The ``about`` of an LQG regulator's weights file (``"controller": "lqg"``)."""


def weights_record(spec: GainSpec, about: dict[str, Any] | None = None) -> dict[str, Any]:
    """The JSON data of a weights file for ``spec`` (``about``: where it comes from: study,
    trial, scenario, method)."""
    w = spec.weights()
    lqg = spec.controller == "lqg"
    states = list(spec.states) if spec.states else list(STATES)
    return {
        "format": FORMAT,
        "about": (LQG_ABOUT if lqg else
                  "the LQR weighting min integral x'Qx + 2x'Nu + u'Ru dt whose gain is K "
                  "(u = -K x); for a gain found by the search, Q = K'RK and N = K'R with R "
                  "the force weight of the design it started from"),
        **({"controller": "lqg"} if lqg else {}),
        **(about or {}),
        "states": states, "forces": list(FORCES),
        "units": {"K": "N per state unit (N/m, N/rad, N s/m, N s/rad)",
                  "Q": "1 / (state unit)^2", "R": "1/N^2", "N": "1 / (state unit N)"},
        "K": np.asarray(spec.K, dtype=float).tolist(),
        "Q": w.Q.tolist(), "R": w.R.tolist(), "N": w.N.tolist(),
    }


def write_weights_file(path: Path, spec: GainSpec, about: dict[str, Any] | None = None
                       ) -> Path:
    """Write ``spec``'s weights file at ``path`` (whole or not at all); return ``path``.

    Raises
    ------
    OutputError
        The file cannot be written.
    """
    text = json.dumps(weights_record(spec, about), indent=1)
    return write_atomic(path, lambda tmp: Path(tmp).write_text(text + "\n", encoding="utf-8"))


def _matrix(data: dict[str, Any], name: str, shape: tuple[int, int], source: str
            ) -> np.ndarray:
    value = data.get(name)
    try:
        out = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{source}: {name} is not a table of numbers") from None
    if out.shape != shape:
        raise ParameterError(f"{source}: {name} must be {shape[0]} x {shape[1]}, "
                             f"not {'x'.join(map(str, out.shape)) or 'a number'}")
    if not np.isfinite(out).all():
        raise ParameterError(f"{source}: {name} holds a value that is not finite")
    return out


def read_weights_file(path: str | Path, car: HalfCar) -> GainSpec:
    """The design of a weights file on ``car``: its ``K`` (checked against its weighting
    when it has ``Q`` and ``N``), or the LQR gain of its ``Q, R, N``.

    Raises
    ------
    ParameterError
        The file cannot be read, is not a weights file, or its numbers are not valid or
        not consistent (the message names the file and the entry).
    """
    source = f"--weights-file {path}"
    from halfcar_tune.output.files import read_small_text

    try:
        text = read_small_text(path, "it")
    except OSError as exc:
        raise ParameterError(f"{source}: cannot read it ({exc.__class__.__name__})") from None
    except ValueError as exc:
        raise ParameterError(f"{source}: {exc}") from None
    try:
        data = json.loads(text)
    except ValueError:
        raise ParameterError(f"{source}: not JSON") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ParameterError(f"{source}: not a weights file (format {FORMAT!r} expected)")
    if data.get("controller", "state") == "lqg":
        return _lqg_regulator(data, car, source)
    if data.get("controller", "state") != "state":
        raise ParameterError(f"{source}: its controller must be state or lqg")
    if data.get("states", list(STATES)) != list(STATES):
        raise ParameterError(f"{source}: its states are not this model's "
                             f"({', '.join(STATES)})")
    n, m = car.B.shape
    R = _matrix(data, "R", (m, m), source)
    if not np.allclose(R, R.T, rtol=1e-9, atol=0.0) or not np.linalg.eigvalsh(R)[0] > 0:
        raise ParameterError(f"{source}: R must be symmetric positive definite")
    K = _matrix(data, "K", (m, n), source) if "K" in data else None
    if "Q" not in data and "N" not in data:
        if K is None:
            raise ParameterError(f"{source}: give K, or the weighting Q, R, N")
        return _stabilising(GainSpec(K, R), car, source)
    w = MatrixWeights(_matrix(data, "Q", (n, n), source), R, _matrix(data, "N", (n, m), source))
    try:
        d = weights_design(car, w)
    except DesignError as exc:
        raise ParameterError(f"{source}: {exc}") from None
    if K is not None:
        err = float(np.abs(d.K - K).max()) / max(float(np.abs(K).max()), math.ulp(1.0))
        if not err <= GAIN_TOLERANCE:
            raise ParameterError(f"{source}: K is not the LQR gain of its Q, R, N (relative "
                                 f"difference {err:.2g})")
        return GainSpec(K, R)
    return GainSpec(d.K, R)


def _lqg_regulator(data: dict[str, Any], car: HalfCar, source: str) -> GainSpec:
    """The LQG regulator gain of a file with ``"controller": "lqg"``: ``K`` over the design
    state its ``states`` name (the plant's states first; the scenario's sampled plant is
    checked to have the same design state where its controller is made), ``R``, and, where
    given, ``Q`` and ``N`` equal to the matched ``K'RK`` and ``K'R`` (to
    :data:`GAIN_TOLERANCE`)."""
    from halfcar_tune.compute.weighting import MAX_LQG_STATES

    m = car.B.shape[1]
    states = data.get("states")
    if (not isinstance(states, list) or not all(isinstance(v, str) for v in states)
            or not len(STATES) <= len(states) <= MAX_LQG_STATES
            or states[:len(STATES)] != list(STATES)):
        raise ParameterError(f"{source}: an LQG regulator's states must name its columns, "
                             f"{', '.join(STATES)} first (at most {MAX_LQG_STATES})")
    R = _matrix(data, "R", (m, m), source)
    if not np.allclose(R, R.T, rtol=1e-9, atol=0.0) or not np.linalg.eigvalsh(R)[0] > 0:
        raise ParameterError(f"{source}: R must be symmetric positive definite")
    K = _matrix(data, "K", (m, len(states)), source)
    spec = GainSpec(K, R, "lqg", tuple(states))
    w = spec.weights()
    for name, want in (("Q", w.Q), ("N", w.N)):
        if name in data:
            got = _matrix(data, name, want.shape, source)
            err = float(np.abs(got - want).max()) / max(float(np.abs(want).max()),
                                                        math.ulp(1.0))
            if not err <= GAIN_TOLERANCE:
                raise ParameterError(f"{source}: {name} is not the matched weighting of K "
                                     f"and R (relative difference {err:.2g})")
    return spec


def _stabilising(spec: GainSpec, car: HalfCar, source: str) -> GainSpec:
    if not np.linalg.eigvals(car.A - car.B @ spec.K).real.max() < 0:
        raise ParameterError(f"{source}: K does not stabilise the plant")
    return spec
