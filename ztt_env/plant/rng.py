"""Per-plant random numbers inside compiled code.

Each plant of a batch owns one 64-bit SplitMix64 state, so a batch of N plants
draws exactly the numbers of N single plants with the same seeds. Gaussian
samples use the Marsaglia–Tsang (2000) ziggurat with 128 layers, whose fast
path costs one integer draw, one compare and one multiply.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["seed_states", "next_u64", "uniform", "normal"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S32 = np.uint64(32)
_S11 = np.uint64(11)


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    kn = np.zeros(128, dtype=np.int64)
    wn = np.zeros(128)
    fn = np.zeros(128)
    m1 = 2147483648.0
    dn = 3.442619855899
    tn = dn
    vn = 9.91256303526217e-3
    q = vn / math.exp(-0.5 * dn * dn)
    kn[0] = int((dn / q) * m1)
    kn[1] = 0
    wn[0] = q / m1
    wn[127] = dn / m1
    fn[0] = 1.0
    fn[127] = math.exp(-0.5 * dn * dn)
    for i in range(126, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        kn[i + 1] = int((dn / tn) * m1)
        tn = dn
        fn[i] = math.exp(-0.5 * dn * dn)
        wn[i] = dn / m1
    return kn, wn, fn


_KN, _WN, _FN = _ziggurat_tables()
_R = 3.442619855899


def seed_states(seeds: np.ndarray | list[int] | int) -> np.ndarray:
    """Turn integer seeds into well-mixed 64-bit generator states.

    Parameters
    ----------
    seeds : int or array_like of int, shape (n,)
        One non-negative seed per plant.

    Returns
    -------
    numpy.ndarray of uint64, shape (n,)
    """
    arr = np.atleast_1d(np.asarray(seeds))
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"seeds must be integers of shape (n,), got {seeds!r}")
    if np.any(arr < 0):
        raise ValueError(f"seeds must be >= 0, got {arr[arr < 0].tolist()}")
    out = np.empty(arr.shape[0], dtype=np.uint64)
    for j, s in enumerate(arr.tolist()):
        out[j] = np.random.SeedSequence(int(s)).generate_state(1, dtype=np.uint64)[0]
    return out


@njit(cache=True)
def next_u64(s: np.uint64) -> tuple[np.uint64, np.uint64]:
    """Advance a SplitMix64 state; return ``(new_state, 64 random bits)``."""
    s = s + _GOLDEN
    z = s
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return s, z ^ (z >> _S31)


@njit(cache=True)
def uniform(s: np.uint64) -> tuple[np.uint64, float]:
    """Return ``(new_state, u)`` with ``u`` uniform in the open interval (0, 1)."""
    s, z = next_u64(s)
    return s, (np.float64(z >> _S11) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _int32(s: np.uint64) -> tuple[np.uint64, int]:
    s, z = next_u64(s)
    u = np.int64(z >> _S32)
    if u >= 2147483648:
        u -= 4294967296
    return s, u


@njit(cache=True)
def _normal_tail(s: np.uint64, hz: int, iz: int) -> tuple[np.uint64, float]:
    while True:
        x = hz * _WN[iz]
        if iz == 0:
            while True:
                s, u1 = uniform(s)
                s, u2 = uniform(s)
                x = -math.log(u1) / _R
                y = -math.log(u2)
                if y + y >= x * x:
                    break
            return s, (_R + x if hz > 0 else -_R - x)
        s, u = uniform(s)
        if _FN[iz] + u * (_FN[iz - 1] - _FN[iz]) < math.exp(-0.5 * x * x):
            return s, x
        s, hz = _int32(s)
        iz = hz & 127
        if abs(hz) < _KN[iz]:
            return s, hz * _WN[iz]


@njit(cache=True)
def normal(s: np.uint64) -> tuple[np.uint64, float]:
    """Return ``(new_state, z)`` with ``z`` standard normal (ziggurat).

    Pure function of the 64-bit state, so the compiled loops keep the
    generator in a register and write it back once per run.
    """
    s, hz = _int32(s)
    iz = hz & 127
    if abs(hz) < _KN[iz]:
        return s, hz * _WN[iz]
    return _normal_tail(s, hz, iz)
