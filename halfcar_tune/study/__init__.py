"""Orchestration layer: everything that runs over many designs and keeps what it found.

Seven sub-packages, one job each, bottom up (a room imports only the rooms below it;
``tests/test_layers.py`` holds the order):

1. :mod:`halfcar_tune.study.problem`: the search problem (what a trial measures and how it
   is constrained, the front, the search configuration, the black-box problem, the local
   solves over a design's weights or gain);
2. :mod:`halfcar_tune.study.store`: where studies live (storage URLs and locks, the batched
   writer into Optuna's tables, the journal file, opening or creating a study, the model
   fingerprint, and the check of everything read back from a shared study);
3. :mod:`halfcar_tune.study.verification`: time-domain verification of a design on the car
   and its pass rule, and the front's stored verdicts;
4. :mod:`halfcar_tune.study.tables`: the trials and the front as tables, the baseline;
5. :mod:`halfcar_tune.study.yardsticks`: the certificates a run is measured against (the
   cached LMI bound, the direct-gain optimum, the sensors' bounds, the H2 cross-check);
6. :mod:`halfcar_tune.study.engine`: the search (its workers, the supervisor of ``--jobs``
   workers, the refinement tasks, the run with its ladder);
7. :mod:`halfcar_tune.study.views`: what the output layer shows of a study (the report's
   data, the robust view, the sensors' view).
"""
