"""Typed tables for the output layer: trials and front, report data, robust view, baseline."""
