"""The parts of Optuna that ``tuning`` relies on keep their shape and behaviour.

pyproject.toml pins Optuna to the minor version these are tested against
(``optuna>=5.1,<5.2``). ``tuning`` reads no private attribute of Optuna; it
relies on public storage methods (a trial addressed by its storage id), on the
public journal-backend interface (its own backend appends without ``fsync``),
and, for the ``bound`` pruner's claim that it changes no proposal, on how TPE
splits the trials it models. This test fails first, naming the part, when
another Optuna version changes one of them.
"""

from __future__ import annotations

import inspect
import math
import re
from pathlib import Path

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from optuna.storages import BaseStorage, JournalStorage, RDBStorage  # noqa: E402
from optuna.storages.journal import (  # noqa: E402
    BaseJournalBackend,
    JournalFileBackend,
    JournalFileOpenLock,
)
from optuna.trial import TrialState  # noqa: E402

from tuning.samplers import TPE_MAX_BELOW, make_sampler  # noqa: E402
from tuning.storage import _journal_backend, open_storage  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _params(fn) -> list[str]:
    return list(inspect.signature(fn).parameters)


def test_the_installed_optuna_is_the_pinned_minor_version():
    pin = re.search(r'"optuna>=(\d+)\.(\d+),<(\d+)\.(\d+)"',
                    (ROOT / "pyproject.toml").read_text())
    assert pin, "pyproject.toml must pin optuna as optuna>=X.Y,<X.Y+1"
    lo = (int(pin[1]), int(pin[2]))
    hi = (int(pin[3]), int(pin[4]))
    have = tuple(int(x) for x in optuna.__version__.split(".")[:2])
    assert lo <= have < hi and hi == (lo[0], lo[1] + 1), (optuna.__version__, lo, hi)


@pytest.mark.parametrize(("fn", "names"), [
    (BaseStorage.get_study_id_from_name, ["self", "study_name"]),
    (BaseStorage.get_trial_id_from_study_id_trial_number, ["self", "study_id",
                                                           "trial_number"]),
    (BaseStorage.set_trial_user_attr, ["self", "trial_id", "key", "value"]),
    (BaseStorage.set_trial_state_values, ["self", "trial_id", "state", "values"]),
    (RDBStorage.record_heartbeat, ["self", "trial_id"]),
    (optuna.storages.fail_stale_trials, ["study"]),
    (optuna.trial.Trial.set_constraint, ["self", "key", "value"]),
    (optuna.study.Study.tell, ["self", "trial", "values", "state", "skip_if_finished"]),
    (JournalFileBackend.read_logs, ["self", "log_number_from"]),
    (JournalFileOpenLock.acquire, ["self"]),
    (JournalFileOpenLock.release, ["self"]),
])
def test_the_public_methods_tuning_calls_keep_their_parameters(fn, names):
    assert _params(fn)[:len(names)] == names, fn.__qualname__


def test_the_journal_backend_interface_is_read_and_append():
    abstract = set(getattr(BaseJournalBackend, "__abstractmethods__", ()))
    assert abstract == {"read_logs", "append_logs"}


def test_our_journal_and_optunas_read_each_other(tmp_path):
    """Trials written through our no-fsync backend load with Optuna's own backend, and
    the reverse: the same file format and lock file."""
    path = str(tmp_path / "s.journal")
    ours = JournalStorage(_journal_backend(path))
    study = optuna.create_study(study_name="s", storage=ours)
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=3)
    theirs = JournalStorage(JournalFileBackend(path, lock_obj=JournalFileOpenLock(path)))
    other = optuna.load_study(study_name="s", storage=theirs)
    other.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=2)
    again = optuna.load_study(study_name="s", storage=JournalStorage(_journal_backend(path)))
    assert [t.params for t in again.get_trials()] == [t.params for t in other.get_trials()]
    assert len(again.get_trials()) == 5


def test_a_trial_is_reached_by_number_through_the_public_storage_api(tmp_path):
    h = open_storage(None, tmp_path)
    study = optuna.create_study(study_name="s", storage=h.storage)
    t = study.ask()
    (tid,) = h.trial_ids(study, [t.number])
    h.storage.set_trial_user_attr(tid, "k", 1)
    h.storage.set_trial_state_values(tid, state=TrialState.FAIL)
    got = study.get_trials()[t.number]
    assert got.user_attrs == {"k": 1} and got.state == TrialState.FAIL


def test_constraints_set_on_a_trial_are_what_tpe_reads():
    study = optuna.create_study()
    t = study.ask()
    t.set_constraint("violations", 2.0)
    study.tell(t, 1.0)
    assert study.get_trials()[0].constraints == {"violations": 2.0}


def _tpe_path(prune: bool, n_trials: int = 90, k: int = TPE_MAX_BELOW) -> list[dict]:
    """A seeded TPE study of a cheap function; with ``prune``, every trial whose value
    is above the ``k``-th best complete one (once there are ``k``) is told PRUNED."""
    study = optuna.create_study(sampler=make_sampler("tpe", 3))
    dist = {f"x{i}": optuna.distributions.FloatDistribution(1e-2, 1e2, log=True)
            for i in range(4)}
    for _ in range(n_trials // 4):
        done = sorted(t.value for t in study.get_trials(states=(TrialState.COMPLETE,)))
        thr = done[k - 1] if len(done) >= k else math.inf
        batch = [study.ask(dist) for _ in range(4)]  # constant liar: asked as running
        for t in batch:
            v = float(sum(np.log(p) ** 2 for p in t.params.values()))
            t.set_constraint("violations", 0.0)
            if prune and v > thr:
                study.tell(t, state=TrialState.PRUNED)
            else:
                study.tell(t, v)
    assert not prune or study.get_trials(states=(TrialState.PRUNED,))
    return [t.params for t in study.get_trials()]


def test_tpe_proposes_the_same_when_trials_outside_its_best_are_pruned():
    """What the ``bound`` pruner relies on: TPE models its best ``min(ceil(0.1 n), 25)``
    complete trials against all the others, whatever their state or value, so telling a
    trial outside the best ``TPE_MAX_BELOW`` as PRUNED changes no later proposal."""
    # 300 trials: TPE's own cap of 25 is reached (0.1 n > 25), so a larger cap would show
    assert _tpe_path(prune=True, n_trials=300) == _tpe_path(prune=False, n_trials=300)
    # and the check can fail: pruning inside TPE's best (the 3rd best of 60) changes the path
    assert _tpe_path(prune=True, n_trials=60, k=3) != _tpe_path(prune=False, n_trials=60, k=3)
