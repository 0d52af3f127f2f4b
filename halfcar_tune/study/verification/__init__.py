"""Time-domain verification of designs on the car, with its nonlinearities and road events."""
