"""Trajectory datasets: the schema, importers of real data, the simulated cohort."""
