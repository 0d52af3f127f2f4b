"""Model layer: vehicle, road, ISO 2631 weighting and scenarios (no design logic)."""
