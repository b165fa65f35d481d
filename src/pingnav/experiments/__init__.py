"""Experiments: one module per experiment (calibration of the simulated walkers, ...)."""
