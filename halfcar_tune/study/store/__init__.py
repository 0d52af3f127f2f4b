"""Where studies live: storages, locks, the batched writer, opening, identity, read-back checks."""
