"""Optuna tuning of the baselines' gains (docs/tuning.md).

Modules, one job each: :mod:`tuning.space` (typed search spaces),
:mod:`tuning.objective` (the docs/model.md §7 score over random curves ×
plants, batched, stage by stage with exact early stops), :mod:`tuning.pool`
(helper processes for shares of the plants), :mod:`tuning.samplers`
(samplers and pruners by name), :mod:`tuning.storage` (journal / SQLite /
PostgreSQL storages, locks, heartbeats), :mod:`tuning.study` (ask-and-tell
workers and the choice on the validation set), :mod:`tuning.report`
(``gains.json``, ``study.md``, figures). The ``ztt tune`` command lives in
:mod:`ztt.tune_command`.
"""
