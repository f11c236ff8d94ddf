"""A twin of a stage: the identification experiment, its records, and the grey-box fit.

The twin is the simulator's own parameter set (:class:`ztt_env.StageParams`) fitted to
what a stage's probes measured under :mod:`ztt_env.twin.design`'s experiment, by the
simulator itself (:mod:`ztt_env.twin.fit`), so the twin and the plant it stands for run the
same chain (docs/twin.md).
"""
