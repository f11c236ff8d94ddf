"""Python front end of the compiled plant: :class:`Plant` and open-loop runs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ztt_env.params import StageParams
from ztt_env.plant import kernel
from ztt_env.plant.packing import pack_batch
from ztt_env.plant.rng import seed_states
from ztt_env.plant.state import PlantState, empty_state

__all__ = ["Plant", "OpenLoopResult", "simulate_open_loop", "resolve_seeds", "check_series"]


def resolve_seeds(seed: int | Sequence[int] | np.ndarray | None, n_envs: int) -> np.ndarray:
    """Return per-plant generator states for ``n_envs`` plants.

    Parameters
    ----------
    seed : int, sequence or 1-D array of int, or None
        A sequence gives plant ``i`` exactly the stream of a single plant seeded
        ``seed[i]``. One int seeds the batch (plant ``i`` gets child ``i`` of
        ``SeedSequence(seed)``; for ``n_envs == 1`` that is the int itself).
        ``None`` draws fresh entropy.
    n_envs : int
        Batch size.

    Returns
    -------
    numpy.ndarray of uint64, shape (n_envs,)
    """
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1)[0])
    if isinstance(seed, np.ndarray) and seed.ndim == 0 and np.issubdtype(seed.dtype, np.integer):
        seed = int(seed)
    if isinstance(seed, (int, np.integer)):
        if n_envs == 1:
            return seed_states([int(seed)])
        if seed < 0:
            raise ValueError(f"seed={seed!r} must be >= 0")
        children = np.random.SeedSequence(int(seed)).spawn(n_envs)
        return np.array([c.generate_state(1, dtype=np.uint64)[0] for c in children],
                        dtype=np.uint64)
    seeds = np.asarray(seed)
    if seeds.shape != (n_envs,):
        raise ValueError(f"seed sequence has shape {seeds.shape}, expected ({n_envs},)")
    return seed_states(seeds)


def check_series(name: str, arr: np.ndarray | Sequence[float], n_envs: int,
                 n_steps: int | None = None) -> np.ndarray:
    """Validate a ``(n_steps, 3)`` or ``(n_envs, n_steps, 3)`` series; return 3-D float64.

    Raises
    ------
    ValueError
        On a wrong shape or a non-finite entry (the message gives the first
        bad index and value).
    """
    a = np.asarray(arr, dtype=float)
    if a.ndim == 2:
        a = np.broadcast_to(a, (n_envs, *a.shape))
    if a.ndim != 3 or a.shape[0] != n_envs or a.shape[2] != 3 or (
            n_steps is not None and a.shape[1] != n_steps):
        want = f"({'n_steps' if n_steps is None else n_steps}, 3) or " \
               f"({n_envs}, {'n_steps' if n_steps is None else n_steps}, 3)"
        raise ValueError(f"{name} has shape {np.shape(arr)}, expected {want}")
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(x) for x in np.argwhere(bad)[0])
        raise ValueError(f"{name} contains a non-finite value {float(a[idx])!r} at index {idx}")
    out = np.ascontiguousarray(a)
    # a broadcast view is read-only, and numba compiles a second specialisation of
    # every kernel for read-only arrays (seconds); hand the kernels a writable copy
    return out if out.flags.writeable else out.copy()


@dataclass(frozen=True)
class OpenLoopResult:
    """Outputs of an open-loop run (batched; SI units).

    Attributes
    ----------
    t : numpy.ndarray, shape (n_steps,)
        Sample times [s].
    effort : numpy.ndarray, shape (n_envs, n_steps, 3)
        Applied Cartesian effort (effort units).
    q_true, q_meas : numpy.ndarray, shape (n_envs, n_steps, 3)
        True and measured pose at ``t`` [m, rad].
    vel : numpy.ndarray, shape (n_envs, n_steps, 3)
        Velocity estimate [m/s, rad/s].
    volts : numpy.ndarray, shape (n_envs, n_steps, 3)
        Amplifier output per actuator over each sample [V].
    flags : numpy.ndarray of int8, shape (n_envs, n_steps)
        Bit 1: amplifier saturated; bit 2: a probe out of range.
    """

    t: np.ndarray
    effort: np.ndarray
    q_true: np.ndarray
    q_meas: np.ndarray
    vel: np.ndarray
    volts: np.ndarray
    flags: np.ndarray

    @property
    def saturated(self) -> np.ndarray:
        """Boolean ``(n_envs, n_steps)``: an amplifier clipped over the sample."""
        return (self.flags & kernel.FLAG_SAT) != 0

    @property
    def probe_out(self) -> np.ndarray:
        """Boolean ``(n_envs, n_steps)``: a probe reading was out of range."""
        return (self.flags & kernel.FLAG_PROBE) != 0


class Plant:
    """A batch of simulated stages stepped together by compiled code.

    Parameters
    ----------
    params : StageParams or sequence of StageParams, optional
        One parameter object for every plant, or one per plant. Default
        ``StageParams()``.
    n_envs : int, optional
        Batch size (default 1, or ``len(params)``).
    seed : int or sequence of int, optional
        Noise seeds, see :func:`resolve_seeds`.

    Examples
    --------
    >>> plant = Plant(seed=0)
    >>> res = plant.run(np.zeros((100, 3)))
    >>> res.q_meas.shape
    (1, 100, 3)
    """

    def __init__(self, params: StageParams | Sequence[StageParams] | None = None,
                 n_envs: int | None = None,
                 seed: int | Sequence[int] | np.ndarray | None = None) -> None:
        params = StageParams() if params is None else params
        if isinstance(params, StageParams):
            self.params: tuple[StageParams, ...] = (params,) * (1 if n_envs is None
                                                                else int(n_envs))
        else:
            self.params = tuple(params)
        self.n_envs = len(self.params)
        if n_envs is not None and int(n_envs) != self.n_envs:
            raise ValueError(f"n_envs={n_envs!r} does not match {self.n_envs} parameter objects")
        if self.n_envs < 1:
            raise ValueError(f"n_envs={self.n_envs} must be >= 1")
        self.dt = self.params[0].dt
        if any(p.dt != self.dt for p in self.params):
            raise ValueError("all plants of a batch must share dt")
        self.packed = pack_batch(list(self.params))
        self.state: PlantState = empty_state(self.n_envs)
        self.reset(seed)

    def reset(self, seed: int | Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """Reseed the noise and put every plant at rest at the zero pose.

        Returns
        -------
        numpy.ndarray, shape (n_envs, 3)
            The first measured pose [m, rad].
        """
        self.state.rng[:] = resolve_seeds(seed, self.n_envs)
        for i in range(self.n_envs):
            kernel.reset_plant(self.packed, self.state, i)
        return self.state.q_meas.copy()

    def step(self, effort: np.ndarray | Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Apply one sample of effort to every plant.

        Parameters
        ----------
        effort : array_like, shape (3,) or (n_envs, 3)

        Returns
        -------
        q_meas : numpy.ndarray, shape (n_envs, 3)
            Measured pose after the step [m, rad].
        flags : numpy.ndarray of int8, shape (n_envs,)
        """
        u = np.asarray(effort, dtype=float)
        u = u[None, None, :] if u.ndim == 1 else (u[:, None, :] if u.ndim == 2 else u)
        u = check_series("effort", u, self.n_envs, 1)
        res = self.run(u)
        return self.state.q_meas.copy(), res.flags[:, 0]

    def run(self, efforts: np.ndarray) -> OpenLoopResult:
        """Run an effort sequence through every plant in one compiled call.

        Parameters
        ----------
        efforts : numpy.ndarray, shape (n_steps, 3) or (n_envs, n_steps, 3)
            Effort per sample (effort units); 2-D input is shared by all plants.

        Returns
        -------
        OpenLoopResult
        """
        u = check_series("efforts", efforts, self.n_envs)
        n, t = u.shape[0], u.shape[1]
        out = [np.empty((n, t, 3)) for _ in range(4)]
        flags = np.zeros((n, t), dtype=np.int8)
        kernel.run_open_loop(self.packed, self.state, u, *out, flags)
        return OpenLoopResult(np.arange(t) * self.dt, u, *out, flags)

    def run_pose(self, efforts: np.ndarray) -> np.ndarray:
        """Run an effort sequence through every plant, the plants in parallel; the true pose.

        Parameters
        ----------
        efforts : numpy.ndarray, shape (n_steps, 3) or (n_envs, n_steps, 3)
            Effort per sample (effort units); 2-D input is shared by all plants.

        Returns
        -------
        numpy.ndarray, shape (n_envs, n_steps, 3)
            True pose at ``t_k`` [m, rad], as :meth:`run`'s ``q_true``.
        """
        u = check_series("efforts", efforts, self.n_envs)
        q = np.empty((u.shape[0], u.shape[1], 3))
        kernel.run_open_loop_pose(self.packed, self.state, u, q)
        return q

    def advance(self, efforts: np.ndarray) -> np.ndarray:
        """Advance every plant through an effort sequence without recording it.

        Parameters
        ----------
        efforts : numpy.ndarray, shape (n_steps, 3) or (n_envs, n_steps, 3)

        Returns
        -------
        numpy.ndarray of int64, shape (n_envs, 2)
            Number of saturated samples and of samples with a probe out of range.
        """
        u = check_series("efforts", efforts, self.n_envs)
        counts = np.zeros((self.n_envs, 2), dtype=np.int64)
        kernel.run_open_loop_final(self.packed, self.state, u, counts)
        return counts


def simulate_open_loop(efforts: np.ndarray, params: StageParams | None = None,
                       seed: int | Sequence[int] | np.ndarray | None = 0) -> OpenLoopResult:
    """Run an open-loop effort sequence on fresh plants (at rest at the zero pose).

    Parameters
    ----------
    efforts : numpy.ndarray, shape (n_steps, 3) or (n_envs, n_steps, 3)
        Effort per sample.
    params : StageParams, optional
        Plant parameters (default ``StageParams()``).
    seed : int or sequence of int, optional
        Noise seed(s), default 0.

    Returns
    -------
    OpenLoopResult
    """
    e = np.asarray(efforts, dtype=float)
    n_envs = e.shape[0] if e.ndim == 3 else 1
    return Plant(params, n_envs=n_envs, seed=seed).run(e)
