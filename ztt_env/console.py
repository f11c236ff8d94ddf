"""What the long commands show on the terminal: progress lines and a progress bar.

Both go to stderr, so that a command's stdout holds only its result.
:func:`log_stderr` is the default ``log`` of every command; :class:`Progress`
is the bar of ``ztt tune`` and ``ztt train``: units done of a total, the rate,
and the time left at that rate.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from tqdm import tqdm

__all__ = ["log_stderr", "Progress", "LINE_EVERY_S", "plural", "rate_text"]

#: Without a bar, seconds between two progress lines [s].
LINE_EVERY_S = 10.0


def log_stderr(line: str) -> None:
    """Print one progress line to stderr and flush it.

    Parameters
    ----------
    line : str
        The line, without its newline.
    """
    print(line, file=sys.stderr, flush=True)


def _rate_text(rate: float) -> str:
    return f"{rate:.1f}" if rate < 100.0 else f"{rate:.0f}"


def plural(unit: str) -> str:
    """Return the plural of a progress unit: ``"trial"`` -> ``"trials"``.

    A unit of several words (``"s of work"``) is already a quantity and stays
    as it is.
    """
    return unit if " " in unit or unit.endswith("s") else unit + "s"


def rate_text(rate: float, unit: str) -> str:
    """Return a rate in words: ``"2.0 trials/s"``, ``"0.5 s of work per second"``.

    Parameters
    ----------
    rate : float
        Units per second [1/s].
    unit : str
        One unit, as :class:`Progress` takes it.
    """
    if " " in unit:
        return f"{_rate_text(rate)} {unit} per second"
    return f"{_rate_text(rate)} {plural(unit)}/s"


class Progress:
    """A progress bar on stderr (tqdm) of units done out of ``total``, with rate and time left.

    Parameters
    ----------
    total : int
        Units of the whole job (trials, env steps), >= 0.
    start : int, optional
        Units already done when the bar starts (a resumed run); the rate
        counts from here. Default 0.
    unit : str, optional
        Name of one unit (``"trial"``, ``"step"``), or a quantity of several
        words (``"s of work"``, shown as it is); default ``"it"``. The bar
        reads ``6/10 trials [00:02<00:02, 2.0 trials/s]``.
    enabled : bool, optional
        Draw the bar (default). False: no bar.
    log : callable, optional
        Without a bar, receives a line of progress every :data:`LINE_EVERY_S`
        seconds; None (default): nothing is shown without a bar.
    clock : callable, optional
        Returns the time [s]; default :func:`time.perf_counter`.
    """

    def __init__(self, total: int, start: int = 0, *, unit: str = "it", enabled: bool = True,
                 log: Callable[[str], None] | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.total, self.start, self.n, self.unit = int(total), int(start), int(start), unit
        self.log, self.clock = log, clock
        self.t0 = self.last_line = clock()
        # the rate is ours (rate_text), in the postfix: tqdm's own reads "2.20s/s of work"
        fmt = ("{l_bar}{bar}| {n_fmt}/{total_fmt} " + plural(unit)
               + " [{elapsed}<{remaining}{postfix}]")
        self.bar = (tqdm(total=self.total, initial=self.start, unit=unit, file=sys.stderr,
                         dynamic_ncols=True, bar_format=fmt) if enabled else None)

    @property
    def rate(self) -> float:
        """Units per second since the bar started [1/s] (0 before any time has passed)."""
        elapsed = self.clock() - self.t0
        return (self.n - self.start) / elapsed if elapsed > 0.0 else 0.0

    @property
    def eta_s(self) -> float | None:
        """Seconds left at the current rate [s]; None while the rate is 0."""
        rate = self.rate
        return max(self.total - self.n, 0) / rate if rate > 0.0 else None

    def update(self, n: int, note: str = "") -> None:
        """Set the units done to ``n`` and show ``note`` (e.g. the best score so far) beside.

        Parameters
        ----------
        n : int
            Units done in all (not an increment).
        note : str, optional
            Shown before the rate.
        """
        n = int(n)
        delta, self.n = n - self.n, n
        rate = rate_text(self.rate, self.unit)
        if self.bar is not None:
            self.bar.set_postfix_str(f"{note}, {rate}" if note else rate, refresh=False)
            self.bar.update(delta)
            return
        now = self.clock()
        if self.log is not None and now - self.last_line >= LINE_EVERY_S:
            self.last_line = now
            eta = self.eta_s
            left = "-" if eta is None else tqdm.format_interval(eta)
            self.log(f"{n}/{self.total} {plural(self.unit)}  {rate}  left {left}"
                     + (f"  {note}" if note else ""))

    def close(self) -> None:
        """Close the bar (draws its final state)."""
        if self.bar is not None:
            self.bar.close()
