"""The task layer: Gymnasium envs over plant + base controller (sits above ``baselines``)."""

from ztt_env.envs.stage_env import ZTTStageEnv, ZTTStageVectorEnv

__all__ = ["ZTTStageEnv", "ZTTStageVectorEnv"]
