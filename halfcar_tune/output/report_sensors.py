"""The report's section on an LQG study's sensors: the set, the ladder of information and
what the sensors cost the front's designs (rendered from a
:class:`~halfcar_tune.study.views.sensors_view.SensorView`)."""

from __future__ import annotations

import math
import statistics

from halfcar_tune.output.document import Block, BulletList, Heading, Paragraph, Table, Text
from halfcar_tune.output.ladder import sensor_ladder_lines
from halfcar_tune.study.views.sensors_view import SensorView

__all__ = ["sensor_blocks"]


def _sensor_table(view: SensorView) -> Table:
    rows = [("sensor", "noise density", "unit", "measures")]
    rows += [(n, f"{d:.3g}", unit, what) for n, d, unit, what in view.sensors]
    return Table(tuple(rows), left=(0, 2, 3))


def _cost_table(view: SensorView) -> Table:
    rows = [("design", "trial", "comfort (LQG, these sensors)",
             "comfort (same weights, state feedback)", "sensor cost")]
    for c in view.chosen:
        cost = f"{100 * (c.ratio - 1):+.1f} %" if math.isfinite(c.state_comfort) else "-"
        state = f"{c.state_comfort:.4g}" if math.isfinite(c.state_comfort) else "fails"
        rows.append((c.label, str(c.trial), f"{c.lqg_comfort:.4g}", state, cost))
    return Table(tuple(rows), left=(0,))


def sensor_blocks(view: SensorView) -> list[Block]:
    """The section's blocks."""
    act = ("an ideal force source" if view.actuator_bandwidth is None
           else f"a first-order lag of {view.actuator_bandwidth:g} Hz")
    out: list[Block] = [
        Heading(2, (Text("The controller from the sensors (sampled LQG)"),)),
        Paragraph((Text(
            f"The designs of this study are sampled LQG controllers: the weights' regulator "
            f"on the state a steady-state Kalman filter estimates from the sensors below, "
            f"read at {view.sample_rate:g} Hz, the command acting {view.delay_samples} "
            f"sample(s) later through {act}. Their x90 are the exact at-sample statistics of "
            "that loop (the tables above). The gains table shows each design's weights as "
            "continuous state feedback, for comparison only: the controller that runs is "
            "written by halfcar-tune controller. The verification section below runs each "
            "controller as on the car: its sensors with their noise, its rate and delay, its "
            "command held and clipped."),)),
        _sensor_table(view),
    ]
    lines = sensor_ladder_lines(view.best, view.lmi_bound, view.bounds)
    if lines:
        out.append(Paragraph((Text(
            "What the information costs. Each rung bounds from below every controller "
            "with that information under the Table 3 limits (the buildability limits are not "
            "imposed, so the bounds stay valid): the LMI bound reads the whole state "
            "continuously; the sampled bound reads it exactly at the sample rate with the "
            "delay; the output-feedback bound is any causal controller of these sensors "
            "(Lagrangian duality over exact LQG optima, docs/sensors.md)."),)))
        out.append(BulletList(tuple((Text(line),) for line in lines)))
    if view.chosen:
        out.append(Paragraph((Text(
            "Sensor cost of the chosen designs: the comfort of each as the LQG controller of "
            "these sensors over that of the same weights as continuous state feedback with "
            "every state measured."),)))
        out.append(_cost_table(view))
    if view.front_ratios:
        r = view.front_ratios
        out.append(Paragraph((Text(
            f"Over the {len(r)} designs of the feasible front the sensor cost is "
            f"{100 * (min(r) - 1):+.1f} % to {100 * (max(r) - 1):+.1f} % (median "
            f"{100 * (statistics.median(r) - 1):+.1f} %). A negative cost means the LQG "
            "controller of those weights does better than their continuous state feedback: "
            "the weights, not the information, limited that design."),)))
    return out
