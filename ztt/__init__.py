"""ztt: the composition root of the toolkit (command line and paper benchmark).

This is the only package allowed to import every layer: ``ztt_env`` (plant,
references, metrics), ``baselines`` (controllers, closed loop), ``tuning`` and
``agents``. The package itself imports only the version; its modules
(:mod:`ztt.cli`, :mod:`ztt.experiments`) import the layers they use.
"""

from ztt_env import __version__

__all__ = ["__version__"]
