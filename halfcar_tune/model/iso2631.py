"""ISO 2631-1 frequency weighting ``Wk`` (vertical whole-body vibration) as a state-space filter.

The rational weighting of ISO 2631-1:1997, Annex A (Eq. A.1 to A.4), is the product of

* a band limit: a 2nd-order Butterworth high-pass at ``f1 = 0.4`` Hz and low-pass at
  ``f2 = 100`` Hz (``Q1 = Q2 = 1/sqrt(2)``),
* an acceleration-velocity transition ``(s + w3) / (s^2 + w4 s / Q4 + w4^2) * w4^2 / w3`` with
  ``f3 = f4 = 12.5`` Hz, ``Q4 = 0.63``,
* an upward step ``(s^2 + w5 s / Q5 + w5^2) / (s^2 + w6 s / Q6 + w6^2)`` with
  ``f5 = 2.37`` Hz, ``Q5 = 0.91``, ``f6 = 3.35`` Hz, ``Q6 = 0.91`` (gain 0.5 below 2 Hz, 1 above
  5 Hz; with that normalisation the product reproduces the standard's Table 3, which the tests
  check).

Each factor is realised as a second-order section with states scaled by its natural
frequency, and the sections are connected in series, so the 8-state filter stays well
conditioned despite its 0.4 Hz to 100 Hz span.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["WK_SECTIONS", "StateSpace", "wk_filter", "wk_gain"]


@dataclass(frozen=True)
class StateSpace:
    """A continuous-time SISO state-space model ``x' = A x + B u``, ``y = C x + D u``."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: float

    def frequency_response(self, f: ArrayLike) -> NDArray[np.complex128]:
        """Complex gain at frequencies ``f`` [Hz]."""
        f = np.atleast_1d(np.asarray(f, dtype=float))
        n = self.A.shape[0]
        s = 2j * math.pi * f
        M = s[:, None, None] * np.eye(n) - self.A
        X = np.linalg.solve(M, np.broadcast_to(self.B, (f.size, n))[..., None])[..., 0]
        # numpy's stubs type the solve as complexfloating[Any, Any] and its product with the
        # float C as float64 (numpy >= 2.4): the value is complex128, said here once
        return np.asarray(X @ self.C + self.D, dtype=np.complex128)


def _w(f: float) -> float:
    return 2 * math.pi * f


# (numerator b2 s^2 + b1 s + b0, denominator s^2 + a1 s + a0), ISO 2631-1 Annex A.
WK_SECTIONS: tuple[tuple[tuple[float, float, float], tuple[float, float]], ...] = (
    ((1.0, 0.0, 0.0), (_w(0.4) * math.sqrt(2), _w(0.4) ** 2)),  # high-pass 0.4 Hz
    ((0.0, 0.0, _w(100.0) ** 2), (_w(100.0) * math.sqrt(2), _w(100.0) ** 2)),  # low-pass 100 Hz
    (
        (0.0, _w(12.5) ** 2 / _w(12.5), _w(12.5) ** 2),
        (_w(12.5) / 0.63, _w(12.5) ** 2),
    ),  # a-v transition
    ((1.0, _w(2.37) / 0.91, _w(2.37) ** 2), (_w(3.35) / 0.91, _w(3.35) ** 2)),  # upward step
)
"""Second-order sections of Wk: ``((b2, b1, b0), (a1, a0))``."""


def _section(b: tuple[float, ...], a: tuple[float, float]) -> StateSpace:
    """``(b2 s^2 + b1 s + b0) / (s^2 + a1 s + a0)`` with both states scaled by ``sqrt(a0)``."""
    b2, b1, b0 = b
    a1, a0 = a
    wn = math.sqrt(a0)
    A = np.array([[-a1, -wn], [wn, 0.0]])
    B = np.array([wn, 0.0])
    C = np.array([(b1 - b2 * a1) / wn, (b0 - b2 * a0) / wn**2])
    return StateSpace(A, B, C, b2)


def _series(first: StateSpace, second: StateSpace) -> StateSpace:
    n1, n2 = first.A.shape[0], second.A.shape[0]
    A = np.block([[first.A, np.zeros((n1, n2))], [np.outer(second.B, first.C), second.A]])
    B = np.concatenate([first.B, second.B * first.D])
    C = np.concatenate([second.D * first.C, second.C])
    return StateSpace(A, B, C, second.D * first.D)


def wk_filter() -> StateSpace:
    """The ISO 2631-1 ``Wk`` weighting as an 8-state filter (input and output in m/s^2)."""
    sections = [_section(b, a) for b, a in WK_SECTIONS]
    out = sections[0]
    for sec in sections[1:]:
        out = _series(out, sec)
    return out


def wk_gain(f: ArrayLike) -> NDArray[np.float64]:
    """Magnitude of ``Wk`` at frequencies ``f`` [Hz]."""
    return np.abs(wk_filter().frequency_response(f))
