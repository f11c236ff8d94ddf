"""Packed layouts: each slot declared once with its size, its offset generated.

The compiled kernels read packed float arrays (the plant's parameters, a
law's gains and state, the loop's running metrics, the env's settings) by
integer offsets, which numba folds in as constants. A layout is written as one
line per slot, its size beside its name; the offsets follow from the order::

    _ACC = Slots()
    A_SSE = _ACC.add(3)  # sum of squared errors, per axis
    A_N = _ACC.add()  # samples
    N_ACC = _ACC.size

so a slot added, removed or resized moves every offset after it, and none is
ever typed by hand.
"""

from __future__ import annotations

__all__ = ["Slots"]


class Slots:
    """A packed layout under construction: slots appended in order.

    Parameters
    ----------
    start : int
        Offset of the first slot (the layout may continue another one), >= 0.
    """

    def __init__(self, start: int = 0) -> None:
        if isinstance(start, bool) or not isinstance(start, int) or start < 0:
            raise ValueError(f"start={start!r} must be an int >= 0")
        self.size = start

    def add(self, n: int = 1) -> int:
        """Append a slot of ``n`` entries and return its offset.

        Parameters
        ----------
        n : int
            Entries of the slot, >= 1 (3 for a per-axis value).

        Returns
        -------
        int
            Offset of the slot's first entry.
        """
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"a slot of n={n!r} entries: n must be an int >= 1")
        first = self.size
        self.size += n
        return first
