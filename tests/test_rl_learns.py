"""RL can learn on this plant at all: SAC cancels a constant offset that no base rejects.

The plant runs without a base controller (``base_controller="none"``) and the
reference holds Z at a constant 0.3 µm, θx = θy = 0: the error is the
constant offset, as a constant input disturbance of the static effort that
holds 0.3 µm (of the opposite sign) would make it at rest. The residual
acts on Z only (``residual_scale=(1, 0, 0)`` effort units). A zero residual
leaves the whole 0.3 µm; the residual that cancels it is a constant action.

SB3's SAC with every hyperparameter at its default, 8 000 steps on 8
sub-envs (1 kHz agent steps, 1 s episodes): its deterministic policy's true
Z RMSE over the zero residual's was 0.16, 0.12 and 0.27 for seeds 0, 1, 2
(mean 0.18, sample standard deviation 0.08 over those 3 runs). The bound 0.6
is the mean plus 5 of those sample standard deviations (a rough spread from
3 runs, hence the wide margin): float32 torch kernels differ across CPUs, so
the run is not bit-reproducible and the test asks for the property, not the
numbers.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

from agents import make_sb3_vec_env  # noqa: E402
from ztt_env.references import from_array  # noqa: E402

OFFSET = 0.3e-6  # m
ENV = {"base_controller": "none", "control_decimation": 10, "residual_scale": (1.0, 0.0, 0.0)}


def _reference():
    pos = np.zeros((3000, 3))
    pos[:, 0] = OFFSET
    return from_array(pos, dt=1e-4)


def _z_rmse(policy, seed: int) -> float:
    """Mean true Z RMSE [µm] of one episode on each of 4 sub-envs."""
    venv = make_sb3_vec_env(4, seed=seed, reference=_reference(), **ENV)
    obs = venv.reset()
    rmse = np.full(4, np.nan)
    while np.isnan(rmse).any():
        obs, _, dones, infos = venv.step(policy(obs))
        for i in np.flatnonzero(dones & np.isnan(rmse)):
            rmse[i] = infos[i]["episode_metrics"]["rmse_true_um_urad"]["Z"]
    venv.close()
    return float(rmse.mean())


def test_sac_cancels_a_constant_offset_in_8000_steps() -> None:
    torch.set_num_threads(1)
    base = _z_rmse(lambda o: np.zeros((len(o), 3), np.float32), seed=7)
    assert base == pytest.approx(OFFSET * 1e6, rel=1e-3)  # nothing rejects the offset
    model = sb3.SAC("MlpPolicy", make_sb3_vec_env(8, seed=0, reference=_reference(), **ENV),
                    device="cpu", seed=0)
    model.learn(8000)
    got = _z_rmse(lambda o: model.predict(o, deterministic=True)[0], seed=7)
    assert got <= 0.6 * base, (got, base)
