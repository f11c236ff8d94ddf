"""Your own policy on the scoreboard: :func:`ztt.scoreboard.policy_entry`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ztt.scoreboard import (
    ScoreboardConfig,
    base_entries,
    policy_entry,
    quick_time_scale,
    run_scoreboard,
)
from ztt_env.calibration import calibrated_reference
from ztt_env.envs.layout import OBS_ERROR


def _zero(obs: np.ndarray) -> np.ndarray:
    return np.zeros((obs.shape[0], 3), dtype=np.float32)


def _quick(entries: list) -> dict:
    cfg = ScoreboardConfig(entries=entries, references=["logo"], speeds=[1.0],
                           nominal_only=True, quick=True)
    return run_scoreboard(cfg, log=lambda s: None, progress=False)


def _cells(data: dict, name: str) -> list[dict]:
    return sorted((c for c in data["cells"] if c["entry"] == name),
                  key=lambda c: (c["reference"], c["speed"], c["plants"]))


@pytest.mark.parametrize("base, env_kwargs", [("smc_ndo", {}),
                                              ("pid", {"control_decimation": 1})])
def test_a_zero_policy_scores_as_its_base(base: str, env_kwargs: dict) -> None:
    """The residual is zero, so the loop is the base's: its cells are the base entry's."""
    mine = policy_entry(_zero, name="zero", base_controller=base, env_kwargs=env_kwargs)
    data = _quick(base_entries([mine]) + [mine])
    got, want = _cells(data, "zero"), _cells(data, base)
    assert got and len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        for key in ("rmse_true", "rmse_measured", "rmse_true_noise_free"):
            assert g[key] == pytest.approx(w[key], rel=1e-9, abs=1e-12), key
        assert (g["saturated"], g["diverged"]) == (w["saturated"], w["diverged"])


def test_a_policy_is_called_once_per_agent_step_for_all_runs() -> None:
    calls: list[int] = []

    def gain(obs: np.ndarray) -> np.ndarray:
        calls.append(obs.shape[0])
        return np.clip(-3e-3 * obs[:, OBS_ERROR:OBS_ERROR + 3], -1, 1)

    mine = policy_entry(gain, name="p", base_controller="pid",
                        env_kwargs={"control_decimation": 1, "reward_weights": (1, 1, 1)})
    data = _quick(base_entries([mine]) + [mine])
    runs = len(data["protocol"]["noise_seeds"]) + 1  # each run also noise-free
    assert set(calls) == {runs}  # every run of the cell in each call
    n = calibrated_reference("logo", speed=1.0, time_scale=quick_time_scale(1.0)).n_steps
    assert n - 1 <= len(calls) <= n + 1  # one call per agent step (one per plant sample)
    cell = _cells(data, "p")[0]
    assert cell["rmse_true"] != _cells(data, "pid")[0]["rmse_true"]


class _Model:
    """Stands in for an SB3 model: ``predict(obs, deterministic=True) -> (action, state)``."""

    def predict(self, obs: np.ndarray, deterministic: bool = False):
        assert deterministic
        return _zero(obs), None


def test_the_entry_record_says_what_it_is() -> None:
    mine = policy_entry(_Model(), name="sb3-model", base_controller="smc_ndo",
                        env_kwargs={"residual_scale": 0.5, "lookahead": (5, 10)})
    data = json.loads(json.dumps(_quick([mine])))
    rec = next(e for e in data["entries"] if e["name"] == "sb3-model")
    assert rec["kind"] == "agent" and rec["controller"] == "smc_ndo"
    assert rec["agent_dir"] is None
    assert rec["policy"] == {"source": "sb3", "type": f"{__name__}._Model",
                             "env_kwargs": {"residual_scale": 0.5, "lookahead": [5, 10]}}
    rec = policy_entry(_zero, name="z").to_dict()
    assert rec["policy"]["source"] == "callable" and rec["policy"]["type"].endswith("._zero")


@pytest.mark.parametrize("kw, match", [
    ({"policy": 3}, "neither callable"),
    ({"base_controller": "lqr"}, "unknown base controller 'lqr'"),
    ({"env_kwargs": {"bogus": 1}}, "unknown env keyword argument"),
    ({"env_kwargs": {"base_controller": "pid"}}, "base_controller="),
])
def test_bad_arguments_raise(kw: dict, match: str) -> None:
    args = {"policy": _zero, "name": "x", **kw}
    with pytest.raises(ValueError, match=match):
        policy_entry(args.pop("policy"), **args)


def test_a_policy_of_the_wrong_shape_is_one_error() -> None:
    mine = policy_entry(lambda obs: np.zeros(3), name="bad")
    with pytest.raises(ValueError, match=r"expected finite actions of shape \(\d+, 3\)"):
        _quick([mine])


def test_an_sb3_model_enters_through_predict() -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from agents import make_sb3_vec_env

    model = PPO("MlpPolicy", make_sb3_vec_env(2, seed=0, base_controller="smc_ndo"),
                device="cpu", seed=0)
    mine = policy_entry(model, name="ppo", base_controller="smc_ndo")
    data = _quick(base_entries([mine]) + [mine])
    assert data["entries"][1]["policy"]["source"] == "sb3"
    cell = _cells(data, "ppo")[0]
    assert cell["diverged"] == 0 and all(v is not None for v in cell["rmse_true"].values())


def test_a_policy_rollout_reports_its_progress() -> None:
    """``progress`` gets the fraction of agent steps done every PROGRESS_EVERY steps."""
    from agents.rollout import PROGRESS_EVERY, policy_residuals
    from baselines import make_controller

    ref = calibrated_reference("logo", speed=50.0)
    seen: list[float] = []
    policy_residuals(_zero, make_controller("pid"), ref, seeds=[0, 1],
                     env_kwargs={"control_decimation": 1}, progress=seen.append)
    n_agent = ref.n_steps  # one agent step per plant sample
    assert len(seen) == n_agent // PROGRESS_EVERY
    assert seen == [PROGRESS_EVERY * (k + 1) / n_agent for k in range(len(seen))]


def test_the_scoreboard_bar_moves_inside_an_agent_unit() -> None:
    """A policy entry's unit of work updates the bar while it runs, not only at its end."""
    from ztt.scoreboard import runs

    got: list[float] = []

    class Runner:
        reports_progress = True

        def __call__(self, refs, plants, seeds, progress=None):  # noqa: ANN001
            for f in (0.25, 0.5, 1.0):
                progress(f)
            raise StopIteration  # enough: only the calls are checked

    with pytest.raises(StopIteration):
        runs._run_entry(Runner(), [calibrated_reference("logo", speed=50.0)], [None], [0],
                        got.append)
    assert got == [0.25, 0.5, 1.0]
