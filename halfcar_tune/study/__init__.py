"""Orchestration layer: everything that runs over many designs and keeps what it found.

Five sub-packages, one job each:

- :mod:`halfcar_tune.study.engine`: the weight search (its configuration, what a trial
  measures, the worker loop, the supervisor of ``--jobs`` workers, the local refinement and the
  front's quality);
- :mod:`halfcar_tune.study.store`: where studies live (storage URLs and locks, the batched
  writer into Optuna's tables, the journal file, opening or creating a study, the model
  fingerprint, and the check of everything read back from a shared study);
- :mod:`halfcar_tune.study.yardsticks`: the certificates a run is measured against (the
  cached LMI bound and the direct-gain optimum);
- :mod:`halfcar_tune.study.verification`: time-domain verification of a design on the car
  (saturation, lag, tyre lift-off, end-stops, road events) and its pass rule;
- :mod:`halfcar_tune.study.tables`: typed tables collected for the output layer (the trials
  and the front, the report's data, the robust view, the paper's baseline).
"""
