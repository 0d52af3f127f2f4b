"""``python -m halfcar_tune.cli``: the ``halfcar-tune`` command."""

from halfcar_tune.cli.app import console

console()
