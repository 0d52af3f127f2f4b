"""The report's account of each verified design's robustness: its disk margin, slowest mode,
static loads and sensor offsets, and the cars within the tolerances it was checked on
(issue 28 item 6; docs/robust-loop.md). The disk-margin plot is ``plots.disk_margin_figure``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from halfcar_tune.output.document import Block, Paragraph, Table, Text
from halfcar_tune.study.verification.verify import Verification

__all__ = ["disk_margin_curves", "robustness_blocks", "robustness_table", "tolerance_paragraph"]


def robustness_table(v: Verification) -> Table | None:
    """The robustness measures of one verified design's loop (None when not computed)."""
    m = v.robustness
    if m is None:
        return None
    dm = m.disk_margin
    rows: list[tuple[str, ...]] = [("measure", "front / f1", "rear / f2")]
    rows.append(("disk margin alpha [-] (+-dB, +-deg, at Hz)",
                 f"{dm.alpha:.3g} (+-{dm.gain_db:.3g} dB, +-{dm.phase_deg:.3g} deg, "
                 f"{dm.frequency:.3g} Hz)", "both inputs at once"))
    rows.append(("slowest mode's time constant [s]", f"{m.time_constant:.3g}", ""))
    for r in m.static.loads:
        ratio = [f"{x:.3g}" if math.isfinite(x) else "n/a" for x in r.ratio]
        rows.append((f"{r.load.name} ({r.load.mass:g} kg): travel [mm] (x passive)",
                     *[f"{1e3 * t:.3g} ({q})" for t, q in zip(r.travel, ratio, strict=True)]))
        rows.append((f"{r.load.name}: steady force [N]", *[f"{f:.4g}" for f in r.force]))
    worst: dict[str, np.ndarray] = {}
    for o in m.static.offsets:
        worst[o.sensor] = np.maximum(worst.get(o.sensor, np.zeros(2)), np.abs(o.force))
    for sensor, f in worst.items():
        rows.append((f"offset on {sensor}: steady force [N]", *[f"{x:.4g}" for x in f]))
    for c in m.gain_cases:
        rows.append((f"actuator gain {c.name}: slowest decay [1/s]",
                     f"{c.decay:.3g}" + ("" if c.stable else " UNSTABLE"), ""))
    if m.saturated:
        slow = min(m.saturated, key=lambda c: c.decay)
        tau = m.saturated_time_constant
        rows.append(("actuators saturated (each delivering 0-1 x its command, "
                     f"{len(m.saturated)} pairs): slowest time constant [s]",
                     f"{tau:.3g}" if math.isfinite(tau) else "UNSTABLE",
                     f"at {slow.name}"))
    return Table(tuple(rows), left=(0,))


def tolerance_paragraph(v: Verification) -> Paragraph | None:
    """How the design fared on the cars within the tolerances (None when not checked)."""
    t = v.tolerance
    if t is None:
        return None
    ratios = [r.ratio for r in t.results if r.stable]
    span = (f"x90 / limit from {min(ratios):.3g} to {max(ratios):.3g} over the stable cars"
            if ratios else "no car stable")
    return Paragraph((Text(
        f"On {len(t.results)} cars within the tolerances (actuator gain 0.7-1.4 at the six "
        "corners and seeded draws of gains, sensor scale, masses, springs and speed"
        + ("; the controller of the table speed nearest the car's (steps of 1 m/s, as "
           "exported)" if t.scheduled else "")
        + f"): {t.passed} pass; {span}; {t.summary().split('; ', 1)[1]}."),))


def robustness_blocks(v: Verification) -> list[Block]:
    """The robustness table and the tolerance paragraph of one verified design."""
    out: list[Block] = []
    table = robustness_table(v)
    if table is not None:
        out.append(table)
    para = tolerance_paragraph(v)
    if para is not None:
        out.append(para)
    return out


def disk_margin_curves(results: Mapping[str, Verification]
                       ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each verified design's disk margin over frequency, ``(f [Hz], 1 / mu [-])``."""
    return {name: (v.robustness.disk_margin.frequencies, v.robustness.disk_margin.curve)
            for name, v in results.items() if v.robustness is not None}
