"""Writing result files so that an interrupted run never leaves a half-written one.

The writer itself lives in the low layer, :func:`ztt_env.files.write_text_atomic`
(one copy for agents, tuning and the experiments); it is re-exported here for the
experiments' modules.
"""

from __future__ import annotations

from ztt_env.files import write_text_atomic

__all__ = ["write_text_atomic"]
