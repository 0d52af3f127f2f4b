"""The weight search: configuration, trial measures, workers, supervision, refinement, front."""
