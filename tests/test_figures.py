"""The figures' scales and labels: what a reader needs to see is on the scale."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import ztt.experiments.figures as F  # noqa: E402
from ztt.experiments.bench import BenchOutcome  # noqa: E402
from ztt.experiments.closed_loop_tests import HysteresisRun, TrackingRun  # noqa: E402


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list:
    """The figures ``ztt.experiments.figures`` draws, kept open instead of saved."""
    kept: list = []

    def keep(fig, path):
        kept.append(fig)
        return path

    monkeypatch.setattr(F, "_save", keep)
    monkeypatch.setattr(F._plt().Figure, "savefig", lambda self, *a, **k: kept.append(self))
    return kept


def _texts(fig) -> list[str]:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_title(loc="left"), ax.get_xlabel(), ax.get_ylabel()]
        if hasattr(ax, "get_zlabel"):
            out.append(ax.get_zlabel())
        leg = ax.get_legend()
        out += [t.get_text() for t in leg.get_texts()] if leg else []
    return out


def _check_words(fig) -> None:
    for text in _texts(fig):
        for bad in ("theta", "[um]", "[urad]", "um]", "urad]"):
            assert bad not in text, text


def _tracking(t_scored: float = 0.5) -> TrackingRun:
    t = np.arange(0, 2.0, 1e-3)
    err = np.zeros((t.size, 3))
    err[:, :] = 1e-8 * np.sin(2 * np.pi * t)[:, None]  # 0.01 µm / µrad in the scored window
    err[t < 0.2] = 5e-6  # a lead-in transient 500 times larger
    ref = np.zeros((t.size, 3))
    return TrackingRun(metrics=None, diverged=False, t=t, ref=ref, q_meas=ref + err,
                       err_meas=err, t_scored=t_scored)


def test_the_error_plot_is_scaled_to_the_scored_window(figures: list, tmp_path) -> None:
    out = BenchOutcome(data={}, tracking={"star": {"PID": _tracking()}})
    F._errors(out, "star", tmp_path / "e.png")
    fig = figures[0]
    for ax in fig.axes:
        lo, hi = ax.get_ylim()
        assert hi < 0.02 and lo > -0.02  # the scored ±0.01, not the lead-in's 5
    _check_words(fig)


def test_every_controller_error_is_readable(figures: list, tmp_path) -> None:
    """PID's error 100x SMC-NDO's: each controller's panels are scaled to its own curve."""
    small, big = _tracking(), _tracking()
    big.err_meas[:] *= 100.0
    out = BenchOutcome(data={}, tracking={"star": {"PID": big, "SMC-NDO": small}})
    F._errors(out, "star", tmp_path / "e.png")
    fig = figures[0]
    axs = np.array(fig.axes).reshape(3, 2)
    for col, amp in ((0, 1.0), (1, 0.01)):  # the scored error's amplitude [µm / µrad]
        for ax in axs[:, col]:
            lo, hi = ax.get_ylim()
            assert 2 * amp < hi - lo < 4 * amp, (col, lo, hi)  # the curve fills the panel
    assert "SMC-NDO, Z: RMSE 0.00707" in _texts(fig)  # 0.01 / sqrt(2)
    _check_words(fig)


def test_closed_loop_hysteresis_loops_are_visible(figures: list, tmp_path) -> None:
    s = np.sin(np.linspace(0, 2 * np.pi, 2000))
    c = np.cos(np.linspace(0, 2 * np.pi, 2000))
    ref = 1e-5 * np.column_stack([s, s, s])
    runs = {key: HysteresisRun(pct_measured=np.full(3, w * 100), pct_true=np.full(3, w * 100),
                               ref=ref, q_meas=ref + 1e-5 * w * np.column_stack([c, c, c]))
            for key, w in (("PID", 0.3), ("SMC-NDO", 0.002))}
    F._hysteresis(BenchOutcome(data={}, hysteresis=runs), tmp_path / "h.png")
    fig = figures[0]
    axs = np.array(fig.axes).reshape(2, 3)
    for row, w in ((0, 0.3), (1, 0.002)):
        for ax in axs[row]:
            lo, hi = ax.get_ylim()
            # the loop's own width (±w of the range) fills the panel
            assert (hi - lo) < 4 * 2 * 10 * w, (row, lo, hi)
    _check_words(fig)


def test_trajectory_labels(figures: list, tmp_path) -> None:
    F._trajectories(BenchOutcome(data={}, tracking={"star": {"SMC-NDO": _tracking()}}),
                    tmp_path / "t.png")
    _check_words(figures[0])


def test_tuning_history_shows_the_best_value() -> None:
    optuna = pytest.importorskip("optuna")
    import matplotlib.pyplot as plt

    from tuning.report import _history
    from tuning.samplers import CONSTRAINT_NAME

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study()
    rng = np.random.default_rng(0)
    for i in range(40):
        trial = study.ask()
        infeasible = i % 3 == 0
        trial.set_constraint(CONSTRAINT_NAME, 1.0 if infeasible else 0.0)
        study.tell(trial, 1000.0 if infeasible else float(rng.uniform(0.4, 3.0)))
    ax = _history(study, plt)
    lo, hi = ax.get_ylim()
    best = min(t.value for t in study.trials if t.value < 1000)
    assert lo < best < hi < 10  # infeasible trials at 1000 do not set the range
    assert any("infeasible" in t.get_text() for t in ax.get_legend().get_texts())
    plt.close(ax.figure)
