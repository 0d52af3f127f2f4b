"""Typed tables of a study's trials for every producer: the trials and the front, and the
paper's baseline."""
