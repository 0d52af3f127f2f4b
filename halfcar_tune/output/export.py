"""What ``controller`` exports, assembled and checked: the law in its balanced realisation,
its float32 error on the verification roads, test vectors and the metadata an ECU team needs.

:func:`build_export` runs the design's law (:mod:`halfcar_tune.compute.controller_law`) on the
car in the time domain (:func:`~halfcar_tune.compute.nonlinear_sampled.simulate_sampled`) over
the verification roads (the four road events at the scenario's speed and 10 s of the
scenario's random road, sensor noise on, seeded), keeps the sensor samples it read, and
replays them through the exported realisation in float64 and float32 against the design's own
realisation in float64: those are the figures written beside the law, and a slice of each
record is the test vectors.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.controller_law import ControllerLaw, balanced_law, law_of, run_law
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.law_loop import closed_loop_commands, loop_noise
from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.nonlinear import hardware_of
from halfcar_tune.compute.nonlinear_sampled import simulate_sampled
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.model.events import EVENT_KINDS, RoadEvent, event_profile
from halfcar_tune.model.road import generate_profile, resample_profile
from halfcar_tune.model.sensors import SENSORS

__all__ = ["CONVENTIONS", "FLOAT32_TARGET", "ControllerExport", "PrecisionCheck", "TestVectors",
           "build_export", "model_digest"]

Array = NDArray[np.float64]

CONVENTIONS: dict[str, str] = {
    "coordinates": "x body heave [m], positive up; theta body pitch [rad], positive nose "
                   "up (front of the body up); xp1, xp2 driver and rear seat heights [m]; "
                   "xt1, xt2 front and rear axle heights [m]; all from static equilibrium, "
                   "positive up",
    "travel": "travel1 = (x + b1 theta) - xt1, travel2 = (x - b2 theta) - xt2 [m]: positive "
              "in extension (body moves away from the axle), zero at static equilibrium",
    "force": "f1, f2 [N] act between body and axle (front, rear): positive pushes body and "
             "axle apart (up on the body, down on the axle)",
    "accelerometers": "absolute acceleration along the body's vertical, gravity removed, "
                      "positive up; sampled at t_k, just before the command computed at t_k "
                      "acts: the force acting at t_k is the previous one held (the design "
                      "model's convention; the other moves the x90 by 3.7e-3, relative, on "
                      "paper-sensors)",
    "pitch_rate": "theta' [rad/s], positive nose up",
    "timing": "every sample: read y[k], compute u[k] with step(), send it; u[k] acts from "
              "sample k + delay_samples and is held over the sample",
    "initialisation": "init() sets the state to zero: the car at rest at its static "
                      "equilibrium; start the controller with the car standing still (any "
                      "other start decays with the controller's own dynamics)",
}
"""Sign and timing conventions, written into every export."""


def model_digest(sp: SampledPlant) -> str:
    """A short digest of the sampled model the controller was designed on (its matrices and
    sensor rows): two exports with the same digest were designed on the same model."""
    h = hashlib.sha256()
    for M in (sp.Phi, sp.Gam, sp.Cy, sp.Dy, sp.Rv, sp.Qw):
        h.update(np.ascontiguousarray(M, dtype=float).tobytes())
    h.update(repr((sp.sample_time, sp.delay_samples, sp.meas.names)).encode())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class PrecisionCheck:
    """The exported realisation replayed on the verification roads' sensor records.

    Attributes
    ----------
    roads : tuple of str
        The records (road events, then the random road).
    samples : int
        Sensor samples replayed in all.
    float64 : tuple of float
        Largest ``|u|`` difference of each command [N], the exported realisation in float64
        against the design's realisation in float64.
    float32 : tuple of float
        The same, the exported realisation in float32.
    design_float32 : tuple of float
        The design's realisation in float32 (what the export avoids).
    saturated : float
        Fraction of the samples whose demand exceeds the clip (the anti-windup's share).
    loop_float32, loop_float64 : tuple of float
        The exported realisation in closed loop with the sampled linear car on 20 s of the
        random road (:func:`~halfcar_tune.compute.law_loop.closed_loop_commands`),
        against the design's realisation in float64 [N]: the error the car sees.
    controller_radius : float
        Spectral radius of the controller on its own (> 1: the controller is unstable, it
        has no balanced realisation and a float replay of it drifts without bound).
    """

    roads: tuple[str, ...]
    samples: int
    float64: tuple[float, float]
    float32: tuple[float, float]
    design_float32: tuple[float, float]
    saturated: float
    loop_float32: tuple[float, float]
    loop_float64: tuple[float, float]
    controller_radius: float

    @property
    def controller_stable(self) -> bool:
        """The controller on its own is stable."""
        return self.controller_radius < 1.0


@dataclass(frozen=True)
class TestVectors:
    """Sensor sequences and the commands the exported law computes from them, from rest.

    Attributes
    ----------
    segments : tuple of str
        The road of each sequence.
    y : tuple of ndarray
        (N_i, ny) sensor samples of each sequence.
    u_float64, u_float32 : tuple of ndarray
        (N_i, 2) commands [N] of :func:`~halfcar_tune.compute.controller_law.run_law` in
        each precision.
    tolerance_float64 : float
        The largest difference [N] from ``u_float64`` a double implementation may show
        (sums in another order).
    tolerance_float32 : float
        The largest difference [N] from ``u_float64`` a float implementation may show:
        :data:`FLOAT32_TARGET`, or twice the float32 error measured on the verification
        roads where that is larger (float implementations differ among themselves by as
        much as from double: their sums round in another order).
    """

    segments: tuple[str, ...]
    y: tuple[Array, ...]
    u_float64: tuple[Array, ...]
    u_float32: tuple[Array, ...]
    tolerance_float64: float
    tolerance_float32: float


@dataclass(frozen=True)
class ControllerExport:
    """Everything ``controller`` writes, checked.

    Attributes
    ----------
    law : ControllerLaw
        The exported law (balanced realisation).
    design_law : ControllerLaw
        The same law in the design's coordinates.
    hankel : ndarray
        Hankel singular values of the controller (:func:`~halfcar_tune.compute.
        controller_law.balanced_law`).
    kind : str
        ``lqg`` (sensors and an estimator) or ``state_feedback`` (the gain on the state).
    scenario : str
    design : dict
        How the design was made (method, weights or gain), as written.
    source : dict or None
        The study and trial it comes from, None for weights given directly.
    x90 : dict
        x90 of the sampled loop [SI] (Table 3 names).
    spectral_radius : float
        Of the sampled closed loop.
    noise : dict
        One-sided noise density of each sensor [unit/sqrt(Hz)] (zero: an ideal state
        measurement).
    digest : str
        :func:`model_digest`.
    precision : PrecisionCheck
    vectors : TestVectors
    """

    law: ControllerLaw
    design_law: ControllerLaw
    hankel: Array
    kind: str
    scenario: str
    design: dict[str, Any]
    source: dict[str, Any] | None
    x90: dict[str, float]
    spectral_radius: float
    noise: dict[str, float]
    digest: str
    precision: PrecisionCheck
    vectors: TestVectors


FLOAT32_TARGET = 0.1
"""The float32 error an export is built to stay within [N] (issue 30's target)."""

LOOP_SECONDS = 20.0
"""[s] of the random road the closed-loop word-length check runs."""

VECTOR_SAMPLES = 250
"""Samples of each test-vector sequence (the start of each road's record)."""


def _records(plant: Plant, sp: SampledPlant, ctrl: LqgController, law: ControllerLaw,
             rng: np.random.Generator) -> list[tuple[str, Array]]:
    """The sensor samples of the car running ``law`` on each verification road."""
    T = sp.sample_time
    s = plant.scenario
    wb = plant.car.params.wheelbase
    out = []
    profiles = [(k, event_profile(RoadEvent(k), wheelbase=wb, speed=s.road.speed, dt=T / 16,
                                  lead=0.1, tail=3.0)) for k in EVENT_KINDS]
    profiles.append(("random", generate_profile(s.road, wheelbase=wb, duration=10.0,
                                                dt=T / 16, rng=rng)))
    for name, prof in profiles:
        r = simulate_sampled(plant, ctrl, sp, resample_profile(prof, T / 4), rng=rng,
                             law=law, keep_sensors=True)
        if r.sensor_samples is None or r.diverged:
            continue
        out.append((name, r.sensor_samples))
    return out


def build_export(plant: Plant, sp: SampledPlant, ctrl: LqgController, *, kind: str,
                 design: dict[str, Any], source: dict[str, Any] | None, x90: dict[str, float],
                 spectral_radius: float, rng: np.random.Generator) -> ControllerExport:
    """The export of ``ctrl`` (designed on ``sp``), clipped at the scenario's actuator
    maximum, with its checks (module docstring); ``rng`` draws the random road and the
    sensor noise of the records."""
    design_law = law_of(ctrl, hardware_of(plant).max_force)
    law, hsv = balanced_law(design_law)
    records = _records(plant, sp, ctrl, design_law, rng)
    e64 = np.zeros(2)
    e32 = np.zeros(2)
    d32 = np.zeros(2)
    sat = 0
    n = 0
    segs, ys, u64s, u32s = [], [], [], []
    for name, y in records:
        ref = run_law(design_law, y)  # the design's realisation in float64: the reference
        b64 = run_law(law, y).command
        b32 = run_law(law, y, precision="float32").command
        e64 = np.maximum(e64, np.abs(b64 - ref.command).max(axis=0))
        e32 = np.maximum(e32, np.abs(b32 - ref.command).max(axis=0))
        d32 = np.maximum(d32, np.abs(run_law(design_law, y, precision="float32").command
                                     - ref.command).max(axis=0))
        sat += int(np.sum(np.any(np.abs(ref.demand) > law.max_force, axis=1)))
        n += y.shape[0]
        segs.append(name)  # the vectors: each record's start (the law is causal, from rest)
        ys.append(y[:VECTOR_SAMPLES])
        u64s.append(b64[:VECTOR_SAMPLES])
        u32s.append(b32[:VECTOR_SAMPLES])
    scale = max((float(np.abs(u).max()) for u in u64s), default=1.0)
    noise_run = loop_noise(sp, LOOP_SECONDS, rng)
    loop_ref = closed_loop_commands(sp, design_law, noise_run)
    l32 = np.abs(closed_loop_commands(sp, law, noise_run, precision="float32")
                 - loop_ref).max(axis=0)
    l64 = np.abs(closed_loop_commands(sp, law, noise_run) - loop_ref).max(axis=0)
    A = design_law.linear()[0]
    radius = float(np.abs(np.linalg.eigvals(A)).max()) if A.size else 0.0
    check = PrecisionCheck(
        roads=tuple(name for name, _ in records), samples=n,
        float64=(float(e64[0]), float(e64[1])), float32=(float(e32[0]), float(e32[1])),
        design_float32=(float(d32[0]), float(d32[1])), saturated=sat / max(n, 1),
        loop_float32=(float(l32[0]), float(l32[1])), loop_float64=(float(l64[0]),
                                                                   float(l64[1])),
        controller_radius=radius)
    vectors = TestVectors(
        segments=tuple(segs), y=tuple(ys), u_float64=tuple(u64s), u_float32=tuple(u32s),
        tolerance_float64=1e-9 * max(scale, 1.0),
        tolerance_float32=max(FLOAT32_TARGET, 2.0 * float(e32.max())))
    noise = {name: float(d) for name, d in zip(sp.meas.names, sp.meas.densities, strict=True)}
    return ControllerExport(
        law=law, design_law=design_law, hankel=hsv, kind=kind, scenario=plant.scenario.name,
        design=dict(design), source=None if source is None else dict(source),
        x90={k: float(v) for k, v in x90.items()}, spectral_radius=float(spectral_radius),
        noise=noise, digest=model_digest(sp), precision=check, vectors=vectors)


def sensor_description(name: str) -> str:
    """What a sensor of the export measures (the catalogue's words, or the state's)."""
    if name in SENSORS:
        return SENSORS[name].description
    return f"the state {name} of the model, measured directly"


def finite(v: float) -> float | None:
    """``v``, or None where it is not finite (JSON has no NaN)."""
    return v if math.isfinite(v) else None
