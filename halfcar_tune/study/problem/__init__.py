"""The search problem: what a design is, how a trial measures and constrains it, the front,
the search configuration, the black-box problem for other optimisers and the local solves
over a design's coordinates. Below every other room of :mod:`halfcar_tune.study`, it imports
none of them.

``DEFAULT_STORAGE`` lives here, in the package's light top module, so that the command line
reads it without importing the problem's machinery.
"""

DEFAULT_STORAGE = "sqlite:///studies/halfcar.db"
"""The storage URL of a search that names none (a SQLite file under ``studies/``)."""
