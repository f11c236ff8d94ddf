"""The paper's experiments on the simulated stage, as ``ztt bench`` runs them.

System identification, resolution, tracking and hysteresis, their
calibration, reports and figures.

This package sits above ``baselines`` and ``ztt_env`` and is used by the CLI only.
"""
