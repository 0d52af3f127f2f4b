"""Orchestration layer: the baseline study and the weight search."""
