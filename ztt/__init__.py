"""ztt: the composition root of the toolkit (command line and paper benchmark).

This is the only package that imports every layer: ``ztt_env`` (plant,
references, metrics), ``baselines`` (controllers, closed loop), ``tuning`` and
``agents``.
"""

from ztt_env import __version__

__all__ = ["__version__"]
