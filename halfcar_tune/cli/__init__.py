"""Command-line interface: ``halfcar-tune COMMAND [options]``, a thin layer over the API.

One module per command or group of commands (:mod:`~halfcar_tune.cli.evaluate`,
:mod:`~halfcar_tune.cli.controller`, :mod:`~halfcar_tune.cli.verify`,
:mod:`~halfcar_tune.cli.baseline`, :mod:`~halfcar_tune.cli.run`,
:mod:`~halfcar_tune.cli.studies` for report, export and dashboard,
:mod:`~halfcar_tune.cli.yardsticks` for crosscheck, bound and direct,
:mod:`~halfcar_tune.cli.scenarios`), each with a ``register`` function, over the options
they share (:mod:`~halfcar_tune.cli._options`); :mod:`~halfcar_tune.cli.app` builds the
parser and holds :func:`main` and :func:`console`.

Every user error (bad option, bad scenario, weights for which no design exists) is printed
on one line and exits with status 2; nothing here imports cvxpy or matplotlib unless the
command needs it.
"""

from __future__ import annotations

from halfcar_tune.cli._options import calibration_notice, parse_weights
from halfcar_tune.cli.app import SIGPIPE_STATUS, console, main

__all__ = ["SIGPIPE_STATUS", "calibration_notice", "console", "main", "parse_weights"]
