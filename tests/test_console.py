"""ztt_env.console: the one stderr line helper and the one progress bar of the long commands."""

from __future__ import annotations

import pytest

from ztt_env.console import LINE_EVERY_S, Progress, log_stderr, plural, rate_text


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_log_stderr_writes_one_line_to_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    log_stderr("hello")
    out = capsys.readouterr()
    assert out.out == "" and out.err == "hello\n"


def test_rate_and_time_left_count_from_the_start() -> None:
    clock = _Clock()
    bar = Progress(100, start=20, unit="trial", enabled=False, clock=clock)
    assert bar.rate == 0.0 and bar.eta_s is None  # no time has passed, nothing measured
    clock.t += 4.0
    bar.update(40)
    assert bar.rate == pytest.approx(5.0)  # 20 trials in 4 s: the 20 before do not count
    assert bar.eta_s == pytest.approx(12.0)  # 60 left at 5 per s
    bar.update(120)
    assert bar.eta_s == 0.0  # past the total: nothing left
    bar.close()


def test_without_a_bar_a_line_every_interval() -> None:
    clock, lines = _Clock(), []
    bar = Progress(1000, unit="step", enabled=False, log=lines.append, clock=clock)
    bar.update(10)
    assert lines == []  # before the first interval
    clock.t += LINE_EVERY_S
    bar.update(100, "val 0.9")
    clock.t += 1.0
    bar.update(110)
    assert lines == ["100/1000 steps  10.0 steps/s  left 01:30  val 0.9"]
    bar.close()


def test_without_a_bar_and_log_nothing_is_shown(capsys: pytest.CaptureFixture[str]) -> None:
    clock = _Clock()
    bar = Progress(10, enabled=False, clock=clock)
    clock.t += 2 * LINE_EVERY_S
    bar.update(5)
    bar.close()
    assert capsys.readouterr() == ("", "")


def test_the_bar_goes_to_stderr_with_the_note(capsys: pytest.CaptureFixture[str]) -> None:
    clock = _Clock()
    bar = Progress(10, start=2, unit="trial", clock=clock)
    clock.t += 2.0
    bar.update(6, "best 0.9000")
    bar.close()
    out = capsys.readouterr()
    assert out.out == ""
    assert "6/10 trials" in out.err and "best 0.9000, 2.0 trials/s" in out.err


def test_a_quantity_unit_reads_as_english(capsys: pytest.CaptureFixture[str]) -> None:
    """The scoreboard counts estimated seconds of work: no 's/s of work' nor 'works/s'."""
    assert plural("trial") == "trials" and plural("s of work") == "s of work"
    assert rate_text(0.5, "s of work") == "0.5 s of work per second"
    assert rate_text(2.0, "trial") == "2.0 trials/s"
    clock = _Clock()
    bar = Progress(400, unit="s of work", clock=clock)
    clock.t += 10.0
    bar.update(5, "logo x1")  # 0.5 s of work per second: tqdm alone writes "2.00s/s of work"
    bar.close()
    err = capsys.readouterr().err
    assert "5/400 s of work" in err and "logo x1, 0.5 s of work per second" in err
    assert "s/s" not in err and "works" not in err
