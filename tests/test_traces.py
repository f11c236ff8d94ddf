"""ztt_env.traces: the one rule that thins a run's traces for the figures."""

from ztt_env.traces import MAX_TRACE, decimate


def test_decimate_keeps_at_most_about_max_points() -> None:
    assert decimate(100) == slice(0, 100, 1)  # short: every sample
    assert decimate(10 * MAX_TRACE) == slice(0, 10 * MAX_TRACE, 10)
    assert len(range(*decimate(10 * MAX_TRACE + 7).indices(10 * MAX_TRACE + 7))) == MAX_TRACE + 1
    assert decimate(4500, 1500) == slice(0, 4500, 3)
