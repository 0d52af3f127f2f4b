"""A fixed-structure output-feedback controller of the ``paper-sensors`` sensor set: the
reference a robust LQG design is measured against (issue 28).

The controller reads the same seven sensors as the sampled LQG controller (two ride-height
sensors, two body and two seat accelerometers, a pitch-rate gyro) at the same rate and with
the same computation delay, and commands each actuator a fixed linear combination of a few
filtered signals. Continuous-time, with ``w = 2 pi f_w`` (the washout corner) and
``tau = 1 / (2 pi f_d)`` (the corner of the filtered derivative):

* an absolute velocity per accelerometer, ``v^(s) = s / (s + w)^2 a(s)``: a leaky
  integrator ``1 / (s + w)`` then a first-order washout ``s / (s + w)``, so that
  ``v^ = (s / (s + w))^2 v`` for the true velocity ``v`` (no static gain: an accelerometer
  bias gives no steady force);
* the pitch rate washed out twice by the same filter, ``q^ = (s / (s + w))^2 q``, so that
  every absolute rate carries the same phase;
* the travel rate of each axle from its ride-height sensor, ``r^ = s / (tau s + 1) t``
  (zero static gain by construction);
* the command of actuator ``i`` (front 1, rear 2)::

      f_i = -c_b,i v^_body,i - c_s,i v^_seat,i - c_r,i r^_i - k_t t_i - sigma_i g_q,i q^

  with ``sigma_1 = +1``, ``sigma_2 = -1``: positive gains resist the body's absolute velocity
  above the axle (skyhook), the seat's absolute velocity, the travel rate (a relative
  damper added to the passive one), the travel (a spring, the only static gain) and the
  pitch rate (the moment ``b1 f1 - b2 f2`` opposes ``q``).

The continuous filter is discretised at the sample time by the bilinear (Tustin) transform,
which maps ``s = 0`` to ``z = 1``: the discrete static gain is the continuous one, zero from
every sensor but the travel sensors (``-k_t`` from each axle's travel sensor to its own
actuator). The command then waits in a buffer of the commands sent and not yet acting, as in
every sampled controller of the project (:mod:`halfcar_tune.compute.lqg`,
:mod:`halfcar_tune.compute.sampled_gain`): ``u[k]`` acts over ``[t_{k+d}, t_{k+d+1})``, and
the accelerometers see the force acting up to the sample (``held_row``). The result is an
:class:`~halfcar_tune.compute.lqg.LqgController` with ``plain=False``, so its statistics,
robustness measures, time-domain simulation and export are those of any sampled controller.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import ParameterError

__all__ = ["SENSORS", "FixedStructureGains", "continuous_filter", "equivalent_state_gain",
           "fixed_structure_controller"]

Array = NDArray[np.float64]

SENSORS: tuple[str, ...] = ("travel1", "travel2", "body_acc1", "body_acc2", "seat_acc1",
                            "seat_acc2", "pitch_rate")
"""The sensors the structure reads (each must be in the sampled plant, in any order)."""


_PAIRS = ("sky_body", "sky_seat", "rel_damping", "pitch")


@dataclass(frozen=True)
class FixedStructureGains:
    """The free numbers of the structure (module docstring), SI units.

    Attributes
    ----------
    sky_body : tuple of float
        ``c_b,i`` [N s/m]: on the washed-out absolute body velocity above axle ``i``
        (integrated ``body_acc_i``).
    sky_seat : tuple of float
        ``c_s,i`` [N s/m]: on the washed-out absolute velocity of seat ``i`` (integrated
        ``seat_acc_i``), applied by actuator ``i``.
    rel_damping : tuple of float
        ``c_r,i`` [N s/m]: on the filtered travel rate of axle ``i``.
    pitch : tuple of float
        ``g_q,i`` [N s/rad]: on the washed-out pitch rate; ``f1 = -g_q,1 q^``,
        ``f2 = +g_q,2 q^``.
    travel_stiffness : float
        ``k_t`` [N/m]: on each axle's travel, ``f_i = -k_t t_i`` (the controller's only
        static gain).
    washout : float
        ``f_w`` [Hz]: corner of the leaky integrators and of the washouts.
    derivative : float
        ``f_d`` [Hz]: corner of the filtered derivative of the travel.
    """

    sky_body: tuple[float, float] = (0.0, 0.0)
    sky_seat: tuple[float, float] = (0.0, 0.0)
    rel_damping: tuple[float, float] = (0.0, 0.0)
    pitch: tuple[float, float] = (0.0, 0.0)
    travel_stiffness: float = 0.0
    washout: float = 0.3
    derivative: float = 30.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            pair = f.name in _PAIRS
            values = tuple(v) if pair and isinstance(v, tuple | list) else (v,)
            if pair and len(values) != 2:
                raise ParameterError(f"{f.name} needs two values (front, rear), got {v!r}")
            if not all(isinstance(x, int | float) and not isinstance(x, bool)
                       and math.isfinite(x) for x in values):
                raise ParameterError(f"{f.name} must be finite numbers, got {v!r}")
        if not self.washout > 0:
            raise ParameterError(f"washout must be a positive frequency in Hz, got "
                                 f"{self.washout!r}")
        if not self.derivative > 0:
            raise ParameterError(f"derivative must be a positive frequency in Hz, got "
                                 f"{self.derivative!r}")

    def to_dict(self) -> dict[str, Any]:
        """The gains as plain JSON values (lists for the pairs)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FixedStructureGains:
        """The gains of :meth:`to_dict`'s mapping.

        Raises
        ------
        ParameterError
            An unknown or malformed entry.
        """
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ParameterError(f"unknown fixed-structure gains {sorted(unknown)}")
        kw: dict[str, Any] = {}
        for k, v in data.items():
            kw[k] = (tuple(float(x) for x in v) if isinstance(v, list | tuple) else float(v))
        return cls(**kw)


def _indices(names: tuple[str, ...]) -> dict[str, int]:
    missing = [s for s in SENSORS if s not in names]
    if missing:
        raise ParameterError(f"the fixed-structure controller needs the sensors "
                             f"{', '.join(missing)} (the sampled plant has {', '.join(names)})")
    return {s: names.index(s) for s in SENSORS}


def continuous_filter(gains: FixedStructureGains, names: tuple[str, ...]
                      ) -> tuple[Array, Array, Array, Array]:
    """``(Ac, Bc, Cc, Dc)``: the continuous controller from the sensors ``names`` (in that
    order) to the two commands [N], ``xf' = Ac xf + Bc y``, ``u = Cc xf + Dc y``.

    States: per accelerometer (``body_acc1, body_acc2, seat_acc1, seat_acc2``) the leaky
    integral ``p`` and its low-passed copy ``r`` (``v^ = p - r``); for the pitch rate two
    low-pass states (``q^ = q - p - r``); per travel sensor the low-passed travel ``e``
    (``r^ = (t - e) / tau``). 12 states.

    Raises
    ------
    ParameterError
        A sensor of :data:`SENSORS` is missing.
    """
    idx = _indices(names)
    ny = len(names)
    w = 2 * math.pi * gains.washout
    tau = 1.0 / (2 * math.pi * gains.derivative)
    n = 12
    A = np.zeros((n, n))
    B = np.zeros((n, ny))
    C = np.zeros((2, n))
    D = np.zeros((2, ny))
    # the accelerometers: p' = -w p + a, r' = -w r + w p, v^ = p - r
    acc = (("body_acc1", 0, gains.sky_body[0]), ("body_acc2", 1, gains.sky_body[1]),
           ("seat_acc1", 0, gains.sky_seat[0]), ("seat_acc2", 1, gains.sky_seat[1]))
    for j, (name, axle, c) in enumerate(acc):
        p, r = 2 * j, 2 * j + 1
        A[p, p] = -w
        B[p, idx[name]] = 1.0
        A[r, r] = -w
        A[r, p] = w
        C[axle, p] -= c
        C[axle, r] += c
    # the pitch rate: p' = -w p + w q, h = q - p, r' = -w r + w h, q^ = h - r
    p, r = 8, 9
    iq = idx["pitch_rate"]
    A[p, p] = -w
    B[p, iq] = w
    A[r, r] = -w
    A[r, p] = -w
    B[r, iq] = w
    for axle, sign in ((0, 1.0), (1, -1.0)):
        g = sign * gains.pitch[axle]
        C[axle, p] += g
        C[axle, r] += g
        D[axle, iq] -= g
    # the travel: e' = (t - e) / tau, r^ = (t - e) / tau; and the spring on t
    for axle, name in enumerate(("travel1", "travel2")):
        e = 10 + axle
        it = idx[name]
        A[e, e] = -1.0 / tau
        B[e, it] = 1.0 / tau
        c = gains.rel_damping[axle]
        C[axle, e] += c / tau
        D[axle, it] -= c / tau + gains.travel_stiffness
    return A, B, C, D


def _tustin(A: Array, B: Array, C: Array, D: Array, T: float
            ) -> tuple[Array, Array, Array, Array]:
    """The bilinear transform ``s = (2 / T) (z - 1) / (z + 1)`` of ``(A, B, C, D)``."""
    n = A.shape[0]
    eye = np.eye(n)
    M = np.linalg.inv(eye - 0.5 * T * A)
    Ad = M @ (eye + 0.5 * T * A)
    Bd = M @ B * T
    Cd = C @ M
    Dd = D + 0.5 * T * C @ M @ B
    return Ad, Bd, Cd, Dd


def equivalent_state_gain(sp: SampledPlant, gains: FixedStructureGains) -> Array:
    """``K`` (2, 12) [N per state unit]: the structure with ideal sensors and no filters,
    ``f = -K x`` on the 12 plant states (each velocity estimate the true velocity, each
    filtered travel rate the true one): what the tables show as the controller's gain.

    The rows come from the sampled plant's sensor rows (the travel rows and the plant's
    own velocity coordinates).
    """
    idx = _indices(sp.meas.names)
    Cy = sp.Cy[:, :12]
    pos = Cy[[idx["travel1"], idx["travel2"]], :6]  # travel = c . q
    # body point above each axle: travel row with the axle's column dropped
    body = pos.copy()
    body[0, 4] = body[1, 5] = 0.0
    seat = np.zeros((2, 6))
    seat[0, 2] = seat[1, 3] = 1.0
    pitch = np.zeros(6)
    pitch[1] = 1.0
    K = np.zeros((2, 12))
    for i, sign in ((0, 1.0), (1, -1.0)):
        K[i, :6] = gains.travel_stiffness * pos[i]
        K[i, 6:] = (gains.sky_body[i] * body[i] + gains.sky_seat[i] * seat[i]
                    + gains.rel_damping[i] * pos[i] + sign * gains.pitch[i] * pitch)
    return K


def fixed_structure_controller(sp: SampledPlant, gains: FixedStructureGains
                               ) -> LqgController:
    """The fixed-structure controller of ``gains`` on ``sp`` (module docstring).

    ``xc = [xf, u[k-1], ..., u[k-L]]``: the Tustin-discretised filter (12 states), then the
    commands sent and not yet acting, the newest first (``L = d``, one more when a sensor
    sees the held force, as in :func:`~halfcar_tune.compute.lqg.lqg_design`'s controller).
    ``u[k] = C xc[k] + D y[k]`` acts ``d = sp.delay_samples`` samples later.

    Parameters
    ----------
    sp : SampledPlant
        Its sensors must include :data:`SENSORS`; the controller's inputs are in the
        plant's sensor order.
    gains : FixedStructureGains
        The free numbers.

    Raises
    ------
    ParameterError
        A sensor is missing.
    """
    names = sp.meas.names
    Af, Bf, Cf, Df = _tustin(*continuous_filter(gains, names), sp.sample_time)
    nf, ny = Bf.shape
    d = sp.delay_samples
    sees_force = bool(np.any(sp.Dy != 0))
    L = d + (1 if sees_force else 0)
    nc = nf + 2 * L

    def sel(j: int) -> Array:  # u[k - j] as rows over xc, j = 1..L
        S = np.zeros((2, nc))
        S[:, nf + 2 * (j - 1):nf + 2 * j] = np.eye(2)
        return S

    A = np.zeros((nc, nc))
    B = np.zeros((nc, ny))
    A[:nf, :nf] = Af
    B[:nf] = Bf
    C = np.zeros((2, nc))
    C[:, :nf] = Cf
    G = np.zeros((nc, 2))
    if L:
        A[nf:nf + 2] = C  # the newest command, C xc + D y (the command_input G = I)
        B[nf:nf + 2] = Df
        G[nf:nf + 2] = np.eye(2)
        for j in range(1, L):
            A[nf + 2 * j:nf + 2 * j + 2, nf + 2 * (j - 1):nf + 2 * j] = np.eye(2)
    apply_row = sel(d) if d >= 1 else np.zeros((2, 0))
    held_row = sel(d + 1) if sees_force else np.zeros((2, nc))
    return LqgController(
        A=A, B=B, C=C, D=Df, sample_time=sp.sample_time, delay_samples=d, inputs=names,
        input_units=sp.meas.units, K=equivalent_state_gain(sp, gains), buffer=L,
        apply_row=apply_row, held_row=held_row, command_input=G, plain=False)
