"""Benchmarks of halfcar-tune (run by ``make bench``, or ``python -m bench [section ...]``; not
a test).

Every speed is reported beside a reference measured in the same run, as a ratio, because the
machines are noisy. Sections:

1. One design evaluation (Riccati + covariance of every response), the search's inner loop:
   median time of ``evaluate_design(plant, make_design(plant, "adm"))`` and of
   ``objectives.measure`` (target 0.3 ms), measured interleaved with two references: one LAPACK
   eigen-decomposition of the 24 x 24 Hamiltonian (the floor of the computation; the 0.3 ms
   target is 2.5 of them, the issue's 0.3 ms over 0.12 ms) and python-control (``control.lqr``
   + ``control.lyap``) on the same problem; the public ``halfcar_tune.evaluate()`` (scenario
   by name) as a ratio to the same design on a prepared plant, and a time-domain simulation
   long enough to estimate every x90 within 3 % (two standard errors).
6. Robust tuning (``paper-robust``, 12 conditions): one trial's measures against the nominal
   one's (as a ratio and per condition), a stored sampled trial against a nominal one, and
   200-trial runs with and without refinement, robust against nominal.
7. The storage: a 200-trial run against the same search on Optuna's in-memory storage, the
   cost per trial as the study grows to 2000, and stored trials per second with 1, 2, 4 and 8
   workers on SQLite, the journal and PostgreSQL.
8. Sampler choice: NSGA-II, multivariate TPE, scrambled Sobol (QMC) and random sampling, each
   with the warm start and the refinement, 200 trials, seeds 0 to 4: hypervolume over the
   20,000-evaluation reference.
9. Peers: the shipped search (200 trials, in process) against pymoo's SMS-EMOA and NSGA-II and
   Optuna's NSGAIISampler on the same problem (``halfcar_tune.problem()``), each at the
   project's design-evaluation count and at its CPU time, seeds 0 to 4: hypervolume, best
   comfort over the LMI bound, and the time to 0.99 of the best known front (the pooled
   fronts of every run of the section). Needs pymoo (the dev extras).
10. Designs that survive the car: the nonlinear simulator's speed, ``run`` with and without
    the front's time-domain verification, and the best comfort that passes over the bound.
12. The robustness measures (issue 28): one trial's evaluation with the scenario's
    ``[robustness]`` limits over the same without them (paper, paper-sensors), and the
    refinement's Jacobian likewise; ``run --trials 200`` wall times are section 10's and 11's.
11. One sampled LQG evaluation on ``paper-sensors`` (issue 19: design, cached filter,
    covariance by blocks) as a ratio to one state-feedback evaluation, interleaved (target
    4), with and without the Wk filters, and the block solve against the full one.
13. The gain refinement (issue 29): 200-trial runs of ``paper``, seeds 0 to 2, with and
    without it (wall time as a ratio), their best feasible comfort over the direct-gain rung
    on the same limits (``direct``, solved from the run's best designs), the feasible
    front's hypervolume over that of 20,000 in-memory NSGA-II evaluations of the weights; a
    peer, CMA-ES (pycma) on the 24 gain entries with a penalty for the limits, at the CPU
    time of one run; and the gain solve under the whole recommended ``[robustness]`` set.
14. The export (issue 30): every front design of a 200-trial ``paper-sensors`` run exported
    as ``controller`` does: its float32 error on the verification roads (target 0.1 N).
15. The fixed-structure reference (issue 28): a skyhook-type output feedback of the
    ``paper-sensors`` sensors (washed-out integrated accelerometers, filtered travel rates, a
    travel stiffness), its 11 gains tuned for comfort under every limit of the LQG search;
    its comfort, margins, tolerance check and time-domain verification.
16. The LQG gain task (issues 28, 29 item 4): a 200-trial ``paper-sensors`` run with and
    without it (wall ratio, best comfort), the LQG direct rung (the regulator solve from four
    starts in the full stages), and the run's best over it, over the output-feedback bound
    and over section 15's reference.

Where each section lives (``python -m bench NAME ...`` or ``make bench NAME ...`` runs only
those named, in the order given):

- ``bench/evaluation.py``: 1 (``evaluation``);
- ``bench/search.py``: 2 (``search``: the weight search's wall time and best comfort) and 3
  (``report``: the study report's wall time);
- ``bench/quality.py``: 4 (``bound``: the LMI yardstick), 5 (``quality``: the search's
  hypervolume and comfort against the references) and 8 (``samplers``);
- ``bench/robust.py``: 6 (``robust``) and 12 (``robustness``);
- ``bench/storage.py``: 7 (``storage``);
- ``bench/peers.py``: 9 (``peers``);
- ``bench/verify.py``: 10 (``verify``);
- ``bench/lqg.py``: 11 and the output-feedback bound's 12 (``lqg``);
- ``bench/gain.py``: 13 (``gain``);
- ``bench/export.py``: 14 (``export``);
- ``bench/fixed_structure.py``: 15 (``fixed``);
- ``bench/lqg_gain.py``: 16 (``lqg-gain``);
- ``bench/common.py``: the timing helpers, the CLI's wall time and the 20,000-evaluation
  reference front of 5, 8 and 13; ``bench/__main__.py``: the runner.
"""
