"""The certificates a run is measured against: the cached LMI bound and the direct-gain optimum."""
