"""Time-domain simulation of a sampled controller on the car with its nonlinearities.

The plant and its nonlinearities are those of :mod:`~halfcar_tune.compute.nonlinear` (the
same exact piecewise-affine recursion and step loop). The controller is the one that runs on
the car (:class:`~halfcar_tune.compute.lqg.LqgController`): every ``T = m dt`` it reads its
sensors, each the exact physical quantity of the simulated car (a travel, a rate, or an
acceleration from the equations of motion of the step's pattern, so a bump-stop or an
airborne wheel shows in the accelerometers) plus its white noise sampled at the rate
(variance ``d^2 fs / 2``, as the design assumes), runs the law of
:mod:`~halfcar_tune.compute.controller_law` (its command clipped at the actuator's maximum
and its state fed the clipped command: the anti-windup of the exported controller), and its
command acts ``delay_samples`` samples later, held over the sample and clipped by the
actuator.

The road must be sampled on a grid that divides the sample time
(:func:`~halfcar_tune.model.road.resample_profile`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.controller_law import ControllerLaw, law_of
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.nonlinear import (
    Hardware,
    Nonlinearities,
    NonlinearResult,
    _cached_system,
    check_run_options,
    hardware_of,
    run_loop,
)
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.road import RoadProfile
from halfcar_tune.model.sensors import SENSORS, sensor_coefficients
from halfcar_tune.model.vehicle import STATES

__all__ = ["sample_steps", "simulate_sampled"]


def sample_steps(sample_time: float, dt: float) -> int:
    """The whole number of road steps ``m`` in a sample, ``m dt = T``.

    Raises
    ------
    ParameterError
        ``dt`` does not divide ``sample_time`` (to 1e-9).
    """
    m = round(sample_time / dt)
    if m < 1 or abs(m * dt - sample_time) > 1e-9 * sample_time:
        raise ParameterError(f"the road's step {dt:.6g} s does not divide the sample time "
                             f"{sample_time:.6g} s (resample the road)")
    return int(m)


def _sensor_rows(plant: Plant, names: tuple[str, ...], ns: int
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(Ps, Qa)``: each sensor over the simulated state and over ``q''``."""
    Ps = np.zeros((len(names), ns))
    Qa = np.zeros((len(names), 6))
    for r, name in enumerate(names):
        if name in STATES:  # a state read directly (a sampled state feedback)
            Ps[r, STATES.index(name)] = 1.0
            continue
        c = np.array(sensor_coefficients(name, plant.scenario.vehicle))
        q = SENSORS[name].quantity
        if q == "displacement":
            Ps[r, :6] = c
        elif q == "velocity":
            Ps[r, 6:12] = c
        else:
            Qa[r] = c
    return Ps, Qa


def simulate_sampled(
    plant: Plant, ctrl: LqgController, sp: SampledPlant, road: RoadProfile, *,
    rng: np.random.Generator, switches: Nonlinearities | None = None,
    hardware: Hardware | None = None, settle: float = 0.0, record_every: int = 1,
    noise: bool = True, law: ControllerLaw | None = None, keep_sensors: bool = False,
) -> NonlinearResult:
    """Simulate the sampled controller ``ctrl`` with the car's nonlinearities on ``road``.

    Parameters
    ----------
    plant : Plant
        Prepared scenario.
    ctrl : LqgController
        The controller (:func:`~halfcar_tune.compute.lqg.lqg_design` on ``sp``).
    sp : SampledPlant
        Its sampled plant (the sensors' names and noise densities are read from it).
    road : RoadProfile
        Road heights at both wheels on a grid whose step divides the sample time.
    rng : numpy.random.Generator
        Source of the sensor noise.
    noise : bool
        Add the sensors' noise (on by default).
    law : ControllerLaw, optional
        The law run (:func:`~halfcar_tune.compute.controller_law.law_of` of ``ctrl`` clipped
        at the nominal hardware's maximum force by default; with ``switches.saturation`` off,
        no clip); another realisation of the same controller, or a law of one's own.
    keep_sensors : bool
        Keep the sensor samples the controller read (``sensor_samples`` of the result).

    The recorded ``f1_cmd, f2_cmd`` are the commands acting (before the clip); the other
    outputs are those of :func:`~halfcar_tune.compute.nonlinear.simulate_nonlinear`.

    Raises
    ------
    ParameterError
        The road's step does not divide the sample time, or a bad option.
    """
    sw = switches if switches is not None else Nonlinearities()
    hw = hardware if hardware is not None else hardware_of(plant)
    check_run_options(record_every, settle)
    simulated = hw.bandwidth if sw.lag else None
    if simulated != sp.actuator_bandwidth:
        def name(bw: float | None) -> str:
            return "an ideal actuator" if bw is None else f"a {bw:g} Hz lag"

        raise ParameterError(f"the controller is designed for {name(sp.actuator_bandwidth)}, "
                             f"the simulated car has {name(simulated)} (switches.lag and the "
                             "hardware's bandwidth must match the sampled plant's)")
    dt = float(road.dt)
    m = sample_steps(ctrl.sample_time, dt)
    K0 = np.zeros((2, 12))
    sysm = _cached_system(plant, K0.tobytes(), K0.shape, hw, sw, dt)
    ns = sysm.Phi.shape[1]
    Ps, Qa = _sensor_rows(plant, ctrl.inputs, ns)
    n_samples = (road.y1.size - 1) // m + 1
    sd = np.sqrt(sp.meas.densities**2 / (2.0 * ctrl.sample_time))
    vk = (rng.standard_normal((n_samples, sd.size)) * sd if noise
          else np.zeros((n_samples, sd.size)))
    if law is None:
        law = law_of(ctrl, hardware_of(plant).max_force)
    cmax = np.asarray(law.max_force, dtype=float) if sw.saturation else np.full(2, np.inf)
    if law.inputs != ctrl.inputs or law.delay_samples != ctrl.delay_samples:
        raise ParameterError("the law's sensors or delay are not the controller's")
    ysave = np.zeros((n_samples if keep_sensors else 0, len(ctrl.inputs)))
    controller = (m, np.ascontiguousarray(law.A0), np.ascontiguousarray(law.B0),
                  np.ascontiguousarray(law.C), np.ascontiguousarray(law.D),
                  np.ascontiguousarray(law.G), cmax, Ps, Qa, vk, int(law.delay_samples),
                  ysave)
    return run_loop(plant, sysm, hw, sw, road, np.zeros(ns), settle=settle,
                    record_every=record_every, sampled=controller)
