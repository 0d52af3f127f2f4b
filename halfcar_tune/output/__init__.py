"""Output layer: reports, plots and the command-line interface helpers."""
