"""The verification's judgement of a design's robustness measures against its scenario's
``[robustness]`` limits (:mod:`halfcar_tune.model.robustness`).

The measures (:mod:`halfcar_tune.compute.robustness`: disk margin, slowest mode, static
loads and offsets, actuator gain cases) are always reported; each limit the scenario sets is
judged, and one that fails is a reason of the verdict, in words and figures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from halfcar_tune.compute.robustness import GainCase, RobustnessMeasures, robustness_constraints
from halfcar_tune.model.robustness import Robustness

__all__ = ["robustness_line", "robustness_reasons"]


def robustness_reasons(m: RobustnessMeasures, limits: Robustness,
                       dense: Sequence[GainCase] = ()) -> tuple[str, ...]:
    """One sentence per ``[robustness]`` limit the loop of ``m`` fails (empty: every limit
    set holds, or none is set). ``dense``: the saturated cases of the verification's finer
    grid (:func:`~halfcar_tune.compute.robustness.saturated_cases`), each of which must be
    stable where ``max_saturated_time_constant`` is set."""
    c = robustness_constraints(m, limits)
    out: list[str] = []
    if c.get("saturated_stability", -1.0) > 0 and not m.saturated:
        out.append("robustness: the stability with the actuators saturated cannot be checked "
                   "(the controller has no input of the command applied, no anti-windup law)")
    elif c.get("saturated_stability", -1.0) > 0:
        slow = min(m.saturated, key=lambda k: k.decay)
        tau = m.saturated_time_constant
        out.append(f"robustness: with the actuators saturated ({slow.name} of the command "
                   "delivered) " + (f"the slowest mode's time constant {tau:.3g} s exceeds "
                                    f"the limit {limits.max_saturated_time_constant:g} s"
                                    if math.isfinite(tau) else
                                    f"a mode grows ({-slow.decay:.3g} 1/s): the loop can "
                                    "settle into a limit cycle at the actuators' limits"))
    unstable = [k for k in dense if not k.stable]
    if limits.max_saturated_time_constant is not None and unstable:
        grows = min(unstable, key=lambda k: k.decay)
        out.append(f"robustness: with the actuators saturated, {len(unstable)} of "
                   f"{len(dense)} pairs of fractions of the command delivered (a finer grid, "
                   "and the schedule's other speeds) are unstable (worst "
                   f"{grows.name}, growth {-grows.decay:.3g} 1/s)")
    dm = m.disk_margin
    if c.get("disk_margin", -1.0) > 0:
        out.append(f"robustness: disk margin alpha {dm.alpha:.3g} (+-{dm.gain_db:.3g} dB, "
                   f"+-{dm.phase_deg:.3g} deg) below the limit {limits.min_disk_margin:g}")
    if c.get("time_constant", -1.0) > 0:
        out.append(f"robustness: the slowest mode's time constant {m.time_constant:.3g} s "
                   f"exceeds the limit {limits.max_time_constant:g} s")
    if c.get("gain_stability", -1.0) > 0:
        out.append(f"robustness: at actuator gain 0.7 or 1.4 a mode decays slower than "
                   f"1 / {limits.max_time_constant:g} s (or grows)")
    for r in m.static.loads:
        for i, axle in enumerate(("front", "rear")):
            low = c.get(f"load_travel_low:{r.load.name}:{axle}", -1.0)
            high = c.get(f"load_travel_high:{r.load.name}:{axle}", -1.0)
            if low > 0 or high > 0:
                out.append(f"robustness: under {r.load.name} the {axle} travel changes "
                           f"{1e3 * r.travel[i]:.3g} mm, {r.ratio[i]:.3g} x the passive car's "
                           f"(allowed 0-{limits.load_travel_ratio:g})")
            if c.get(f"load_force:{r.load.name}:f{i + 1}", -1.0) > 0:
                out.append(f"robustness: under {r.load.name} f{i + 1} asks a steady "
                           f"{r.force[i]:.4g} N (limit {limits.load_force:g} N)")
    worst: dict[str, tuple[float, str]] = {}
    for o in m.static.offsets:
        f = float(np.abs(o.force).max())
        if f > worst.get(o.sensor, (-1.0, ""))[0]:
            worst[o.sensor] = (f, o.offset.name)
    for sensor, (f, name) in worst.items():
        if any(c.get(f"offset_force:{sensor}:f{i}", -1.0) > 0 for i in (1, 2)):
            out.append(f"robustness: {name} on {sensor} asks a steady {f:.4g} N (limit "
                       f"{limits.offset_force:g} N)")
    return tuple(out)


def robustness_line(m: RobustnessMeasures) -> str:
    """The measures in one line [SI units and dB, deg]."""
    dm = m.disk_margin
    seats = [r for r in m.static.loads if r.load.place.startswith("seat")]
    load = max((float(np.abs(r.force).max()) for r in seats), default=math.nan)
    ratios = [float(v) for r in seats for v in r.ratio if math.isfinite(v)]
    span = f"{min(ratios):.3g}-{max(ratios):.3g}" if ratios else "n/a"
    offset = m.static.worst_offset_force() if m.static.offsets else math.nan
    stable = "stable" if m.stable_gain_range else "NOT stable"
    tau = m.saturated_time_constant
    saturated = ("" if math.isnan(tau) else
                 "; with the actuators saturated (each delivering 0-1 x its command) "
                 + (f"slowest mode {tau:.3g} s" if math.isfinite(tau) else "NOT stable"))
    return (f"robustness ({m.kind} loop): disk margin alpha {dm.alpha:.3g} (+-{dm.gain_db:.3g}"
            f" dB, +-{dm.phase_deg:.3g} deg) at {dm.frequency:.3g} Hz; slowest mode "
            f"{m.time_constant:.3g} s; a 75 kg passenger: travel {span} x the passive car's, "
            f"steady force up to {load:.4g} N; worst sensor offset {offset:.4g} N; {stable} "
            f"at actuator gain 0.7 and 1.4{saturated}")
