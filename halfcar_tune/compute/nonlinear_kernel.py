"""The step loop of the time-domain simulation (:mod:`halfcar_tune.compute.nonlinear`),
compiled with numba: the piecewise-affine recursion of the car with its nonlinearities, and
a continuous feedback or a sampled controller's law
(:mod:`halfcar_tune.compute.controller_law`) in it. One job: the loop; the model, its
matrices and the results are :mod:`~halfcar_tune.compute.nonlinear`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["DIVERGED", "step_loop"]

DIVERGED = 1e3
"""A state entry beyond this (m, rad, m/s, rad/s; 1000 times it for a force, N) ends the
simulation as diverged."""

_KERNEL: Any = None

def step_loop() -> Any:
    """The compiled step loop :func:`_loop` (numba imported and the loop compiled on first
    use, cached on disk)."""
    global _KERNEL
    if _KERNEL is None:
        import numba

        _KERNEL = numba.njit(cache=True, nogil=True,
                             fastmath={"reassoc", "contract", "nsz", "arcp"})(_loop)
    return _KERNEL


def _loop(Phi, Hu, Hc, Hy, Hs, Kc, V, Wphi, Wa, Wb, Wc, Wd, y1, y2, dt, s0,
          lag, sat_on, fmax, lift_on, load, kt, ct, stop_on, lim, ks, b1, b2, k_settle,
          record_every, out, counts, m_steps, Acont, Bcont, cA, cB, cC, cD, cG, cmax, Ps, Qa,
          noise, delay, ysave):
    """The step loop (plain Python; compiled by numba in :func:`_kernel`).

    ``out`` (22, T_rec) receives :data:`NONLINEAR_OUTPUTS`; ``counts`` (8,) the steps after
    ``k_settle`` saturated (2), lifted off (2), in a stop (2), and the stop entries (2).
    Returns the number of steps done (less than the road's when the state diverged).

    ``m_steps = 0``: the continuous feedback ``-Kc s``. ``m_steps > 0``: a sampled
    controller run every ``m_steps`` steps on the sensors ``y = Ps s + Qa q'' + noise[j]``
    (``q''`` from the continuous matrices of the step's pattern, with the force held over
    the last interval): the law of :mod:`halfcar_tune.compute.controller_law`, ``u = cC xc +
    cD y``, ``xc+ = cA xc + cB y + cG clip(u, cmax)``, its command acting ``delay`` samples
    later and held (a held command is a "saturated" pattern's constant). The recorded and
    counted command is the demand ``u``; the actuator clips it at ``fmax``. ``ysave``
    (samples, ny) receives the sensor samples (or is empty: nothing kept).
    """
    T = y1.shape[0]
    ns = s0.shape[0]
    nw = Wphi.shape[0]
    s = s0.copy()
    sn = np.empty(ns)
    w1 = np.zeros(nw)
    w2 = np.zeros(nw)
    wn = np.empty(nw)
    c = np.zeros(4)
    uc = np.zeros(2)
    ucmd = np.zeros(2)
    f = np.zeros(2)
    tf = np.zeros(2)
    stop_force = np.zeros(2)
    inside = np.zeros(2, dtype=np.bool_)
    nc = cA.shape[0]
    xc = np.zeros(nc)
    xcn = np.zeros(nc)
    ny = Ps.shape[0]
    yk = np.zeros(ny)
    buf = np.zeros((delay + 1, 2))
    ua = np.zeros(2)
    act = np.zeros(2)
    held = np.zeros(2)
    a1 = 0.0
    a2 = 0.0
    for i in range(ns):
        a1 += V[0, i] * s[i]
        a2 += V[1, i] * s[i]
    for k in range(T):
        p = 0
        # road slope over the step (the last sample is held)
        if k + 1 < T:
            r1 = (y1[k + 1] - y1[k]) / dt
            r2 = (y2[k + 1] - y2[k]) / dt
        else:
            r1 = 0.0
            r2 = 0.0
        # tyres
        d1 = s[4] - y1[k]
        d2 = s[5] - y2[k]
        lin1 = load[0] - kt[0] * d1 - ct[0] * (s[10] - r1)
        lin2 = load[1] - kt[1] * d2 - ct[1] * (s[11] - r2)
        tf[0] = lin1
        tf[1] = lin2
        c[2] = 0.0
        c[3] = 0.0
        if lift_on:
            for j in range(2):
                if tf[j] < 0.0:  # airborne over this step: no tyre force, the static load
                    c[2 + j] = -load[j]  # is what the linear model's tyre would carry
                    tf[j] = 0.0
                    p += 4 << j
                    if k >= k_settle:
                        counts[2 + j] += 1
        # end-stops
        tr1 = s[0] + b1 * s[1] - s[4]
        tr2 = s[0] - b2 * s[1] - s[5]
        c[0] = 0.0
        c[1] = 0.0
        stop_force[0] = 0.0
        stop_force[1] = 0.0
        if stop_on:
            for j in range(2):
                tr = tr1 if j == 0 else tr2
                hit = tr > lim[j] or tr < -lim[j]
                if hit:  # the stop's force -ks (tr -+ lim): stiffness in the pattern, the
                    excess = tr - lim[j] if tr > 0 else tr + lim[j]  # offset held here
                    stop_force[j] = -ks[j] * excess
                    c[j] = ks[j] * lim[j] if tr > 0 else -ks[j] * lim[j]
                    p += 16 << j
                    if k >= k_settle:
                        counts[4 + j] += 1
                        if not inside[j]:
                            counts[6 + j] += 1
                inside[j] = hit
        # commands and the saturation pattern
        if m_steps > 0:
            if k % m_steps == 0:  # a sample: read the sensors, run the controller
                q = p + 3  # the pattern with both commands held
                for r in range(ny):
                    v = noise[k // m_steps, r]
                    for i in range(ns):
                        v += Ps[r, i] * s[i]
                    for a in range(6):
                        qa = Qa[r, a]
                        if qa != 0.0:
                            d_ = (Bcont[q, 6 + a, 0] * held[0] + Bcont[q, 6 + a, 1] * held[1]
                                  + Bcont[q, 6 + a, 6] * y1[k] + Bcont[q, 6 + a, 7] * y2[k]
                                  + Bcont[q, 6 + a, 8] * r1 + Bcont[q, 6 + a, 9] * r2)
                            for j in range(4):
                                d_ += Bcont[q, 6 + a, 2 + j] * c[j]
                            for i in range(ns):
                                d_ += Acont[q, 6 + a, i] * s[i]
                            v += qa * d_
                    yk[r] = v
                    if ysave.shape[0] > 0:
                        ysave[k // m_steps, r] = v
                for j in range(2):
                    u = 0.0
                    for i in range(nc):
                        u += cC[j, i] * xc[i]
                    for r in range(ny):
                        u += cD[j, r] * yk[r]
                    buf[0, j] = u
                    ua[j] = min(max(u, -cmax[j]), cmax[j])
                for i in range(nc):
                    v = 0.0
                    for jj in range(nc):
                        v += cA[i, jj] * xc[jj]
                    for r in range(ny):
                        v += cB[i, r] * yk[r]
                    for j in range(2):
                        v += cG[i, j] * ua[j]
                    xcn[i] = v
                for i in range(nc):
                    xc[i] = xcn[i]
                for j in range(2):
                    act[j] = buf[delay, j]
                for dd in range(delay, 0, -1):
                    for j in range(2):
                        buf[dd, j] = buf[dd - 1, j]
            p += 3
            for j in range(2):
                ucmd[j] = act[j]
                uc[j] = act[j]
                if sat_on and abs(act[j]) > fmax[j]:
                    uc[j] = fmax[j] if act[j] > 0 else -fmax[j]
                    if k >= k_settle:
                        counts[j] += 1
                held[j] = uc[j]
                f[j] = s[12 + j] if lag else uc[j]
        else:
            for j in range(2):
                u = 0.0
                for i in range(ns):
                    u -= Kc[j, i] * s[i]
                ucmd[j] = u
                uc[j] = 0.0
                if sat_on and abs(u) > fmax[j]:
                    p += 1 << j
                    uc[j] = fmax[j] if u > 0 else -fmax[j]
                    if k >= k_settle:
                        counts[j] += 1
            for j in range(2):
                if lag:
                    f[j] = s[12 + j]
                elif (p >> j) & 1:
                    f[j] = uc[j]
                else:
                    f[j] = ucmd[j]
        # record
        if k % record_every == 0:
            m = k // record_every
            for i in range(6):
                out[i, m] = s[i]
            out[6, m] = a1
            out[7, m] = a2
            out[8, m] = f[0]
            out[9, m] = f[1]
            out[10, m] = d1
            out[11, m] = d2
            out[12, m] = tr1
            out[13, m] = tr2
            e1 = Wd * a1
            e2 = Wd * a2
            for i in range(nw):
                e1 += Wc[i] * w1[i]
                e2 += Wc[i] * w2[i]
            out[14, m] = e1
            out[15, m] = e2
            out[16, m] = ucmd[0]
            out[17, m] = ucmd[1]
            out[18, m] = tf[0]
            out[19, m] = tf[1]
            out[20, m] = stop_force[0]
            out[21, m] = stop_force[1]
        # the step
        big = False
        for i in range(ns):
            v = (Hy[p, i, 0] * y1[k] + Hy[p, i, 1] * y2[k] + Hs[p, i, 0] * r1
                 + Hs[p, i, 1] * r2 + Hu[p, i, 0] * uc[0] + Hu[p, i, 1] * uc[1])
            for j in range(4):
                v += Hc[p, i, j] * c[j]
            for j in range(ns):
                v += Phi[p, i, j] * s[j]
            sn[i] = v
            if not abs(v) < (DIVERGED if i < 12 else 1e3 * DIVERGED):
                big = True
        if big:
            return k + 1
        n1 = 0.0
        n2 = 0.0
        for i in range(ns):
            s[i] = sn[i]
            n1 += V[0, i] * s[i]
            n2 += V[1, i] * s[i]
        for i in range(nw):
            v = Wa[i] * a1 + Wb[i] * n1
            for j in range(nw):
                v += Wphi[i, j] * w1[j]
            wn[i] = v
        for i in range(nw):
            w1[i] = wn[i]
        for i in range(nw):
            v = Wa[i] * a2 + Wb[i] * n2
            for j in range(nw):
                v += Wphi[i, j] * w2[j]
            wn[i] = v
        for i in range(nw):
            w2[i] = wn[i]
        a1 = n1
        a2 = n2
    return T
