"""Range checks of a reference: the probe gaps it implies against the probes' range."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from ztt_env.params import StageParams
from ztt_env.references.container import Reference

__all__ = ["probe_margin", "check_in_range"]


@lru_cache(maxsize=1)
def _default_params() -> StageParams:
    return StageParams()



def _gaps(ref: Reference | ArrayLike, params: StageParams | None) -> tuple[np.ndarray,
                                                                             StageParams]:
    params = _default_params() if params is None else params
    pos = ref.pos if isinstance(ref, Reference) else np.asarray(ref, dtype=float)
    return params.gap0 + pos @ params.probe_geometry.T, params


def _margin(gaps: np.ndarray, params: StageParams) -> float:
    return float(min(gaps.min(), (params.probe_range - gaps).min()))


def probe_margin(ref: Reference | ArrayLike, params: StageParams | None = None) -> float:
    """Smallest distance of any probe gap to either end of its range [m].

    Parameters
    ----------
    ref : Reference or array_like
        A reference, or a pose series of shape (n, 3) [m, rad, rad].
    params : StageParams, optional
        Probe geometry, ``gap0`` and ``probe_range``; default ``StageParams()``.

    Returns
    -------
    float
        ``min(gap, probe_range − gap)`` over all samples and probes, with
        ``gap = gap0 + M @ q``; negative if a gap leaves ``[0, probe_range]``.
    """
    gaps, params = _gaps(ref, params)
    return _margin(gaps, params)


def check_in_range(ref: Reference | ArrayLike, params: StageParams | None = None) -> float:
    """Raise if a probe gap leaves its range; return the margin [m] otherwise.

    Parameters
    ----------
    ref : Reference or array_like
        A reference, or a pose series of shape (n, 3) [m, rad, rad].
    params : StageParams, optional
        Default ``StageParams()``.

    Returns
    -------
    float
        :func:`probe_margin`, >= 0.

    Raises
    ------
    ValueError
        Naming the reference, its per-axis peak |pose| and the worst gap.
    """
    gaps, params = _gaps(ref, params)
    margin = _margin(gaps, params)
    if margin >= 0.0:
        return margin
    worst = np.minimum(gaps, params.probe_range - gaps)
    k, probe = np.unravel_index(int(np.argmin(worst)), worst.shape)
    pos = ref.pos if isinstance(ref, Reference) else np.asarray(ref, dtype=float)
    name = ref.name if isinstance(ref, Reference) else "<array>"
    peak = np.max(np.abs(pos), axis=0)
    raise ValueError(
        f"reference {name!r} drives probe {probe + 1} out of its range: gap "
        f"{gaps[k, probe] * 1e6:.3f} µm at sample {k} is outside [0, "
        f"{params.probe_range * 1e6:g}] µm (peak |Z| {peak[0] * 1e6:.3f} µm, |theta_x| "
        f"{peak[1] * 1e6:.3f} µrad, |theta_y| {peak[2] * 1e6:.3f} µrad); reduce the amplitude")
