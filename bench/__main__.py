"""The runner: ``python -m bench [section ...]`` runs the sections named (every one, in this
order, by default)."""

from __future__ import annotations

import argparse

import bench

from .evaluation import bench_evaluation
from .export import bench_export
from .fixed_structure import bench_fixed
from .gain import bench_gain
from .lqg import bench_lqg
from .lqg_gain import bench_lqg_gain
from .peers import bench_peers
from .quality import bench_bound, bench_quality, bench_samplers
from .robust import bench_robust, bench_robustness
from .search import bench_report, bench_search
from .storage import bench_storage
from .verify import bench_verify

SECTIONS = {"evaluation": bench_evaluation, "search": bench_search, "report": bench_report,
            "bound": bench_bound, "quality": bench_quality, "robust": bench_robust,
            "storage": bench_storage, "samplers": bench_samplers, "peers": bench_peers,
            "lqg": bench_lqg, "verify": bench_verify, "robustness": bench_robustness,
            "gain": bench_gain, "export": bench_export, "fixed": bench_fixed,
            "lqg-gain": bench_lqg_gain}


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench", description=bench.__doc__)
    parser.add_argument("sections", nargs="*", help=f"any of {', '.join(SECTIONS)} (all)")
    args = parser.parse_args()
    for name in args.sections or SECTIONS:
        if name not in SECTIONS:
            parser.error(f"unknown section {name!r}")
        SECTIONS[name]()


if __name__ == "__main__":
    main()
