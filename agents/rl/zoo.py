"""The RL Baselines3 Zoo on ``ZTTStage-v2`` (the ``zoo`` extra: ``rl-zoo3``, ``sb3-contrib``).

- :data:`HYPERPARAMS`: the shipped hyperparameter files, one per algorithm in the
  Zoo's format and named as the Zoo names them (``sac.yml``, ``td3.yml``,
  ``ppo.yml``, ``tqc.yml``, ``crossq.yml``, ``ppo_lstm.yml``), each keyed by the
  env id, for ``python -m rl_zoo3.train --conf-file``;
- :class:`BandCurves`: the env wrapper those files name: every episode on a
  ``random`` curve of one speed band or of rest-to-rest moves
  (:data:`ztt_env.protocol.BANDS_WITH_MOVES`), the curves ``ztt train`` trains
  and validates on;
- :func:`load_zoo_policy`: a model the Zoo saved, as a policy ``obs -> action``
  for the scoreboard (``policy_entry``) and for
  :meth:`agents.validation.Validator.score_policy`.
"""

from __future__ import annotations

import pickle
import re
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from rl_zoo3.utils import ALGOS

from baselines.gains_file import DEFAULT_GAINS, TUNED_SMC_NDO, read_gains_file
from ztt_env.protocol import BANDS_WITH_MOVES, SPLITS, band_references

__all__ = ["ENV_ID", "ZOO_ALGOS", "HYPERPARAMS", "hyperparams_path", "BandCurves",
           "episode_starts", "ZooPolicy", "load_zoo_policy"]

#: The env id the files are keyed by.
ENV_ID = "ZTTStage-v2"
#: The Zoo's names of the algorithms with a shipped hyperparameter file.
ZOO_ALGOS: tuple[str, ...] = ("sac", "td3", "ppo", "tqc", "crossq", "ppo_lstm")
#: The folder of the shipped hyperparameter files (``agents/data/zoo``).
HYPERPARAMS = Path(str(resources.files("agents") / "data" / "zoo"))
#: The env's base-controller names the scoreboard knows, as (controller, gains file).
_BASES = {"pid": ("pid", None), "smc": ("smc", None), "smc_ndo": ("smc_ndo", None),
          TUNED_SMC_NDO: ("smc_ndo", DEFAULT_GAINS)}
# observation entries that are exactly 0 at the env's starting state (docs/env.md): the
# velocity estimate, base effort and NDO estimate (3-11) and the previous action (last 3)
_AT_REST = np.r_[3:12, -3:0]


def hyperparams_path(algo: str) -> Path:
    """Return the shipped hyperparameter file of ``algo`` (a name of :data:`ZOO_ALGOS`)."""
    if algo not in ZOO_ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; allowed: {', '.join(ZOO_ALGOS)}")
    return HYPERPARAMS / f"{algo}.yml"


class BandCurves(gym.Wrapper):
    """Each episode on a ``random`` curve of one band: the speed bands and the moves.

    The band is drawn uniformly at every reset, the curve's seed uniformly from
    the env's ``reference_split`` (training seeds for a training env, validation
    seeds for an env made with ``reference_split="validation"``), the path
    ``episode_duration`` seconds long; the plant and the noise stay the env's
    (``randomize``). The draws come from a generator seeded by the first
    ``reset(seed=...)``.

    Parameters
    ----------
    env : gymnasium.Env
        A ``ZTTStage-v2`` env (its ``reference`` is replaced at every reset).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        cfg = env.unwrapped.config
        self._split = SPLITS[cfg.reference_split]
        self._split_name = cfg.reference_split
        self._duration = float(cfg.episode_duration)
        self._options = dict(cfg.reference_options)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a band and a curve, then reset the env on it (``options`` may override)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        band = BANDS_WITH_MOVES[int(self._rng.integers(len(BANDS_WITH_MOVES)))]
        s = int(self._rng.integers(self._split.start, self._split.stop))
        ref = band_references(self._split_name, [s], duration=self._duration, bands=[band],
                              **self._options)[0]
        return self.env.reset(seed=seed, options={"reference": ref, **(options or {})})


def episode_starts(obs: np.ndarray) -> np.ndarray:
    """Return which rows of ``obs`` (n, obs_dim) are the env's first observation.

    At the env's starting state (at rest, controller state zero) the velocity
    estimate, the base effort, the NDO estimate and the previous action are
    exactly 0; after one step with sensor noise they are not.
    """
    return np.all(np.asarray(obs)[:, _AT_REST] == 0.0, axis=1)


class ZooPolicy:
    """A model the Zoo saved, as a policy ``obs (n, obs_dim) -> actions (n, 3)``.

    Its deterministic action, after the run's ``VecNormalize`` observation
    statistics when it has them. A recurrent model (``ppo_lstm``) keeps its
    LSTM state per row between calls and starts it afresh on a row at the
    env's first observation (:func:`episode_starts`) and whenever the number
    of rows changes; rows are runs stepped together, as the scoreboard and
    the validation step them.

    Attributes
    ----------
    algo : str
        The Zoo's name of the algorithm.
    model : stable_baselines3.common.base_class.BaseAlgorithm
    env_kwargs : dict
        The env's keyword arguments the model trained with.
    path : Path
        The model's file.
    """

    def __init__(self, algo: str, model: Any, env_kwargs: dict[str, Any], path: Path,
                 obs_normalizer: Any = None) -> None:
        self.algo = algo
        self.model = model
        self.env_kwargs = dict(env_kwargs)
        self.path = path
        self._norm = obs_normalizer
        self._recurrent = algo == "ppo_lstm"
        self._state: Any = None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Return the deterministic actions for ``obs`` (n, obs_dim) float32, shape (n, 3)."""
        raw = np.asarray(obs, dtype=np.float32)
        x = raw if self._norm is None else self._norm.normalize_obs(raw)
        if not self._recurrent:
            return np.asarray(self.model.predict(x, deterministic=True)[0])
        start = episode_starts(raw)
        if self._state is None or self._state[0].shape[1] != len(raw):
            self._state, start = None, np.ones(len(raw), dtype=bool)
        action, self._state = self.model.predict(x, state=self._state, episode_start=start,
                                                 deterministic=True)
        return np.asarray(action)

    def entry_kwargs(self) -> dict[str, Any]:
        """Return the keyword arguments of ``policy_entry`` beside the policy and its name.

        Returns
        -------
        dict
            ``base_controller`` and ``gains`` (the shipped tuned gains for the
            env's ``"tuned_smc_ndo"``, else None: the paper's) and ``env_kwargs``
            (the training env's, less its base).

        Raises
        ------
        ValueError
            A base the scoreboard has no entry for (``"none"``, another name).
        """
        kw = dict(self.env_kwargs)
        name = str(kw.pop("base_controller", "smc_ndo"))
        if name not in _BASES:
            raise ValueError(f"the model trained over base_controller={name!r}; the "
                             f"scoreboard takes {', '.join(_BASES)}")
        ctrl, gains_file = _BASES[name]
        gains = None if gains_file is None else read_gains_file(gains_file, ctrl)[1].to_dict()
        return {"base_controller": ctrl, "gains": gains, "env_kwargs": kw}


def _model_file(path: Path) -> Path:
    if path.suffix == ".zip":
        return path
    for name in (f"{ENV_ID}.zip", "best_model.zip"):
        if (path / name).is_file():
            return path / name
    raise ValueError(f"{str(path)!r} holds no {ENV_ID}.zip nor best_model.zip; give a Zoo "
                     "run folder (e.g. logs/sac/ZTTStage-v2_1) or a model .zip")


def _normalization_file(model_file: Path) -> Path | None:
    """Return the ``VecNormalize`` statistics of a model file, or None.

    A checkpoint ``<prefix>_<n>_steps.zip`` of SB3's ``CheckpointCallback`` with
    ``save_vecnormalize=True`` has them in ``<prefix>_vecnormalize_<n>_steps.pkl``;
    the run's final model in ``ZTTStage-v2/vecnormalize.pkl``.
    """
    m = re.fullmatch(r"(.+)_(\d+)_steps", model_file.stem)
    if m:
        own = model_file.parent / f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl"
        if own.is_file():
            return own
    final = model_file.parent / ENV_ID / "vecnormalize.pkl"
    return final if final.is_file() else None


def _read_yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    with open(path) as f:  # the Zoo writes them with yaml.dump (OrderedDict tags)
        return dict(yaml.load(f, Loader=yaml.UnsafeLoader) or {})


def load_zoo_policy(path: str | Path, algo: str | None = None) -> ZooPolicy:
    """Load a model the Zoo saved, with its normalisation and env keyword arguments.

    Parameters
    ----------
    path : str or Path
        A run folder of ``rl_zoo3.train`` (``logs/ALGO/ZTTStage-v2_N``: its
        ``ZTTStage-v2.zip``, else ``best_model.zip``) or a model file in one
        (``rl_model_<steps>_steps.zip``, a checkpoint of ``--save-freq``).
        A checkpoint's own normalisation statistics are used when SB3's
        ``CheckpointCallback(save_vecnormalize=True)`` wrote them beside it,
        else the run's final ones (``--save-freq`` saves none: a checkpoint of a
        run with ``normalize`` then runs with the end's statistics).
    algo : str, optional
        The Zoo's name of the algorithm (default: the run's ``args.yml``).

    Returns
    -------
    ZooPolicy
        The env keyword arguments are the run's as the Zoo's ``enjoy`` reads
        them (``config.yml``'s, replaced by ``--env-kwargs`` if the run had
        them).

    Raises
    ------
    ValueError
        No model file, or no algorithm known for it.
    """
    p = Path(path)
    model_file = _model_file(p)
    meta = model_file.parent / ENV_ID
    args = _read_yaml(meta / "args.yml")
    config = _read_yaml(meta / "config.yml")
    algo = algo or args.get("algo")
    if algo not in ALGOS:
        raise ValueError(f"algo={algo!r} for {str(model_file)!r}: give one of "
                         f"{', '.join(ZOO_ALGOS)}")
    env_kwargs = dict(config.get("env_kwargs") or {})
    if args.get("env_kwargs"):
        env_kwargs = dict(args["env_kwargs"])
    norm = None
    stats = _normalization_file(model_file)
    if stats is not None:
        with open(stats, "rb") as f:  # a file the Zoo (or its checkpoint callback) wrote
            norm = pickle.load(f)
    model = ALGOS[algo].load(str(model_file), device="cpu",
                             custom_objects={"learning_rate": 0.0,
                                             "lr_schedule": lambda _: 0.0,
                                             "clip_range": lambda _: 0.0})
    return ZooPolicy(str(algo), model, env_kwargs, model_file, norm)
