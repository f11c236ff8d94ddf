"""ztt_env: a simulated 3-DOF (Z, θx, θy) piezo flexure stage.

The plant, references, metrics and the compiled closed loop
(:mod:`ztt_env.loop`) know nothing of a controller's gains, of tuning or of
agents. The task layer ``ztt_env.envs`` (the Gymnasium envs) is registered
here by string entry points and imported only when an env is made; it finds
named base controllers through :mod:`ztt_env.loop.registry`.
"""

from ztt_env._numba_cache import install_cache_locator
from ztt_env._version import __version__

install_cache_locator()  # before any kernel module is imported

from gymnasium.envs.registration import register, registry  # noqa: E402

from ztt_env.params import (  # noqa: E402
    NominalModel,
    RandomizationSpec,
    StageParams,
    nominal_model,
)

if "ZTTStage-v2" not in registry:
    register(
        id="ZTTStage-v2",
        entry_point="ztt_env.envs.stage_env:ZTTStageEnv",
        vector_entry_point="ztt_env.envs.stage_env:ZTTStageVectorEnv",
    )

__all__ = ["NominalModel", "RandomizationSpec", "StageParams", "nominal_model", "__version__"]
