"""Speed of the nonlinear time-domain simulator (not a test): simulated seconds per second of
one core, for Table 5 ADM and today's best-comfort design #100 (saturated nearly all the
time) on the default scenario with every nonlinearity on.

``.venv/bin/python scripts/nonlinear_speed.py [--duration S]``

Reports the ratio to real time in process CPU time (one core, whatever else the machine
runs) and in wall time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from halfcar_tune.cli import parse_weights
from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.compute.nonlinear import simulate_nonlinear
from halfcar_tune.model.road import generate_profile
from halfcar_tune.model.scenario import Weights

W100 = ("x=0.0060278424227622465,theta=999.9951520536031,xp1=0.1067463964650017,"
        "xp2=999.9443788744669,xt1=2.5218268991286847,xt2=0.001186195063245457,"
        "xp1_acc=18.912169947502473,xp2_acc=18.605983430127797,f1=0.0017508022134676904,"
        "f2=0.03857109003973819")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=300.0, help="simulated seconds")
    args = ap.parse_args()
    plant = prepare("paper")
    road = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=args.duration, dt=5e-4, rng=np.random.default_rng(0))
    designs = {"Table 5 ADM": make_design(plant, "adm"),
               "#100": make_design(plant, "adm", Weights.from_mapping(parse_weights(W100)))}
    simulate_nonlinear(plant, designs["#100"].K, road)  # compile (or load the cache)
    print(f"{args.duration:g} s of road at {road.dt * 1e3:.4g} ms steps "
          f"({road.y1.size} steps), every nonlinearity on, record every 4th step")
    for name, d in designs.items():
        c0, w0 = time.process_time(), time.perf_counter()
        r = simulate_nonlinear(plant, d.K, road, record_every=4, settle=10.0)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        print(f"{name:<12} {args.duration / cpu:7.0f} x real time (CPU), "
              f"{args.duration / wall:7.0f} x (wall); saturated "
              f"{100 * r.saturated_fraction[0]:.3g} / {100 * r.saturated_fraction[1]:.3g} %")


if __name__ == "__main__":
    main()
