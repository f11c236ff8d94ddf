"""The learners' hyperparameters: their defaults, and the budget of the least-squares fit.

An :class:`~agents.config.AgentConfig` holds only the hyperparameters given
(``hyper``); :func:`default_hyper` fills in the rest. Plain numbers, no
torch: a config is resolved and compared (``--resume``) without the ``rl`` extra.
"""

from __future__ import annotations

from typing import Any

from agents.config import ALGOS, AgentConfig
from ztt_env.validation import check_int

__all__ = ["INIT_CURVES", "INIT_ITERS", "LEARNING_STARTS", "default_hyper", "with_default_hyper",
           "fit_budget"]

#: Default number of training curves (and plants) of the fit.
INIT_CURVES = 48
#: Default number of Gauss-Newton steps after the linear fit (chosen on validation with the
#: agent at the plant's rate: 12 steps 0.570, 6 steps 0.631; docs/agents.md).
INIT_ITERS = 12
#: SAC's and TD3's env steps (summed over the sub-envs) before learning starts: ten 2.7 s
#: episodes at 1 kHz; not re-tuned for the 10 kHz agent, where each of 16 sub-envs runs 6 %
#: of one episode before learning starts (docs/agents.md).
LEARNING_STARTS = 10 * 2700


def default_hyper(algo: str, n_envs: int, init: str = "zero") -> dict[str, Any]:
    """Default hyperparameters of ``algo`` for ``n_envs`` plants (JSON-serialisable).

    ``actor_net`` and ``critic_net`` are the hidden layer sizes (an empty actor:
    the residual is a linear function of the features, through the tanh bound,
    i.e. a learned filter of the lookahead, and of the fed-back entries with
    ``features="all"``); ``init_std`` the
    initial exploration std in action units (the bound is 1); ``utd``
    gradient steps per env step (off-policy: ``gradient_steps = utd · n_envs``);
    ``init_curves`` and ``init_iters`` the training curves and Gauss-Newton
    steps of the least-squares initialisation (``AgentConfig.init``,
    :func:`agents.rl.feedforward.fit_feedforward`; the whole of ``"linear"``'s
    hyperparameters, :func:`agents.linear.train.train_linear`);
    ``actor_learning_rate`` (SAC, TD3; None: ``learning_rate``) is 1e-5 after
    that initialisation (``init`` ``"lstsq"``): at the critic's 3e-4 the actor
    drifted away from the fitted feed-forward within 50 000 steps (docs/agents.md).

    Parameters
    ----------
    algo : {"sac", "td3", "ppo", "linear"}
    n_envs : int
        Plants stepped together.
    init : {"zero", "lstsq"}
        The actor's initialisation (``AgentConfig.init``).

    Returns
    -------
    dict
    """
    fit = {"init_curves": INIT_CURVES, "init_iters": INIT_ITERS}
    if algo in ("sac", "td3"):
        return {"actor_net": [], "critic_net": [64, 64], "learning_rate": 3e-4,
                "batch_size": 256, "buffer_size": 300_000, "gamma": 0.95, "tau": 0.005,
                "utd": 0.125, "learning_starts": LEARNING_STARTS, "critic_warmup": 2000,
                "init_std": 0.05, "per_axis": True, **fit,
                "actor_learning_rate": 1e-5 if init == "lstsq" else None}
    if algo == "ppo":
        return {"actor_net": [], "critic_net": [64, 64], "learning_rate": 1e-4,
                "n_steps": 256, "batch_size": 1024,
                "n_epochs": 5, "gamma": 0.95, "gae_lambda": 0.9, "init_std": 0.05,
                "clip_range": 0.1, "per_axis": True, **fit}
    if algo == "linear":
        return fit
    raise ValueError(f"unknown algorithm {algo!r}; allowed: {list(ALGOS)}")


def with_default_hyper(cfg: AgentConfig) -> AgentConfig:
    """Return ``cfg`` with :func:`default_hyper` under its given ``hyper``."""
    return cfg.replace(hyper={**default_hyper(cfg.algo, cfg.n_envs, cfg.init), **cfg.hyper})


def fit_budget(cfg: AgentConfig) -> tuple[int, int]:
    """Return the training curves and Gauss-Newton steps of ``cfg``'s least-squares fit.

    Returns
    -------
    n_curves : int
        ``hyper["init_curves"]`` (default :data:`INIT_CURVES`), >= 1.
    iters : int
        ``hyper["init_iters"]`` (default :data:`INIT_ITERS`), >= 0.

    Raises
    ------
    ValueError
        One line naming the bad value.
    """
    return (check_int("init_curves", cfg.hyper.get("init_curves", INIT_CURVES), lo=1),
            check_int("init_iters", cfg.hyper.get("init_iters", INIT_ITERS), lo=0))
