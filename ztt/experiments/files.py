"""A re-export of :func:`ztt_env.files.write_text_atomic`, the one atomic writer.

Import the writer from :mod:`ztt_env.files`. This module stays only while
:mod:`ztt.experiments.heldout` imports it from here; it goes with that import.
"""

from __future__ import annotations

from ztt_env.files import write_text_atomic

__all__ = ["write_text_atomic"]
