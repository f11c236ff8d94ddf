"""The task layer: Gymnasium envs over the compiled closed loop of :mod:`ztt_env.loop`."""

from ztt_env.envs.stage_env import ZTTStageEnv, ZTTStageVectorEnv

__all__ = ["ZTTStageEnv", "ZTTStageVectorEnv"]
