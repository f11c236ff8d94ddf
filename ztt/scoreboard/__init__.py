"""The scoreboard: every entry on the test protocol of docs/model.md §7, in one table.

Entries are the paper's three baselines (``pid``, ``smc``, ``smc_ndo`` with
the Table 2 gains), tuned gains (kind ``"tuned"``, from a gains file),
residual agents and your own policies (kind ``"agent"``) and iterative
learning control over a base controller (kind ``"ilc"``, a reference row that
learns on the test trajectory itself). Each runs every test reference at
every speed on two plant sets:

- ``nominal``: the nominal plant with the noise seeds
  :data:`~ztt_env.protocol.TEST_NOISE_SEEDS` (mean over the seeds);
- ``test``: the randomised plants of :func:`~ztt_env.protocol.test_plants`,
  noise seed :data:`~ztt_env.protocol.TEST_PLANT_NOISE_SEED` (mean and worst
  over the plants).

Per cell (entry × reference × speed × plant set): true- and measured-pose
RMSE per axis [µm, µrad]; the ratio to SMC-NDO with the paper's gains (per
axis, :func:`ztt_env.score.cell_ratio`: the mean over the cell's runs of the
per-run ratio on the same plant and noise seed); saturated samples, probe-out
samples and divergences; and the same entry's true-pose RMSE with sensor
noise and ADC off (``params.replace(sensor_noise=False, quantization=False)``):
the part of the error that is not the sensor's.

The package's rooms, by job:

- :mod:`~ztt.scoreboard.entries`: :class:`Entry`, :class:`RunMetrics`,
  :class:`Runner` and the gain sets' entries;
  :mod:`~ztt.scoreboard.agent_entries`: agents and your own policy;
  :mod:`~ztt.scoreboard.ilc_entry`: ILC; :mod:`~ztt.scoreboard.selection`:
  the entries of a run from what was asked for;
- :mod:`~ztt.scoreboard.config`: :class:`ScoreboardConfig`, the cases and
  the runs of each;
- :mod:`~ztt.scoreboard.estimates`: the units of work and the rough wall time;
- :mod:`~ztt.scoreboard.runs`: :func:`run_scoreboard` (the controller
  entries of a case run in one :func:`baselines.evaluate.evaluate` call, the
  others through their runner, ILC and twins in processes of their own);
- :mod:`~ztt.scoreboard.scoring`: the cells and scores;
- :mod:`~ztt.scoreboard.reports`: ``scoreboard.md``, the terminal tables,
  :func:`write_scoreboard` and :func:`run_and_report`.

The command line (``ztt scoreboard``, ``compare``, ``eval``) and its
parsing are in :mod:`ztt.scoreboard_command`.
"""

from ztt.scoreboard.agent_entries import agent_entries, policy_entry
from ztt.scoreboard.config import (
    PLANT_SETS,
    QUICK_TEST_PLANTS,
    QUICK_TIME_SCALE,
    ScoreboardConfig,
    quick_time_scale,
)
from ztt.scoreboard.entries import (
    BASELINES,
    DEFAULT_SELECTORS,
    KINDS,
    SELECTORS,
    Entry,
    MissingDefaultError,
    RunMetrics,
    Runner,
    base_entries,
    baseline_entry,
    own_controllers,
    read_gains,
    tuned_comparison,
    tuned_entries,
)
from ztt.scoreboard.estimates import estimate_seconds, plan_text
from ztt.scoreboard.ilc_entry import (
    DEFAULT_ILC_BASE,
    ILC_BASES,
    ILC_QUICK_DESIGN,
    ILC_QUICK_TRIALS,
    ILC_SPEEDS,
    ILC_TRIALS,
    ilc_entry,
)
from ztt.scoreboard.reports import (
    run_and_report,
    score_table,
    scoreboard_markdown,
    summary_text,
    timing_text,
    write_scoreboard,
)
from ztt.scoreboard.runs import run_scoreboard
from ztt.scoreboard.scoring import NOISE_FLOOR_RATIO
from ztt.scoreboard.selection import default_entries
from ztt.scoreboard.twin_entry import twin_entry

__all__ = [
    "BASELINES", "own_controllers", "KINDS", "SELECTORS", "DEFAULT_SELECTORS", "twin_entry",
    "PLANT_SETS",
    "QUICK_TIME_SCALE", "quick_time_scale",
    "QUICK_TEST_PLANTS", "NOISE_FLOOR_RATIO", "ILC_TRIALS", "ILC_SPEEDS", "ILC_BASES",
    "DEFAULT_ILC_BASE", "ILC_QUICK_TRIALS", "ILC_QUICK_DESIGN",
    "Entry", "Runner", "RunMetrics", "ScoreboardConfig", "MissingDefaultError",
    "baseline_entry", "tuned_entries", "agent_entries", "base_entries", "tuned_comparison",
    "policy_entry", "ilc_entry", "read_gains", "default_entries",
    "estimate_seconds", "plan_text", "run_scoreboard", "score_table", "scoreboard_markdown",
    "summary_text",
    "timing_text", "write_scoreboard", "run_and_report",
]
