"""Computation layer: LQR designs, closed-loop covariance and simulation."""
