"""ztt_env.console: the one stderr line helper and the one progress bar of the long commands."""

from __future__ import annotations

import pytest

from ztt_env.console import LINE_EVERY_S, Progress, log_stderr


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
    assert lines == ["step 100/1000  10.0 steps/s  left 01:30  val 0.9"]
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
    assert "6/10" in out.err and "best 0.9000, 2.0 trials/s" in out.err
