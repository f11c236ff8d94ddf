"""ztt_env: a simulated 3-DOF (Z, θx, θy) piezo flexure stage.

The plant and references of the toolkit. This package knows nothing of
controllers, tuning or agents.
"""

from ztt_env.params import NominalModel, RandomizationSpec, StageParams, nominal_model

__version__ = "0.1.0"

__all__ = ["NominalModel", "RandomizationSpec", "StageParams", "nominal_model", "__version__"]
