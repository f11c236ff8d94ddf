"""Optuna storages from a URL, with the locks and liveness checks several workers need.

Accepted ``--storage`` values:

- nothing: a journal file ``study.journal`` in the output directory
  (``JournalStorage(JournalFileBackend(path))``, which Optuna recommends for
  several processes on one machine);
- a path ending in ``.journal`` or ``.log``, or ``journal:PATH``: that journal file;
- ``sqlite:///FILE``: an RDB storage in one SQLite file (one process);
- ``postgresql://USER[:PASSWORD]@HOST[:PORT]/DB`` (driver psycopg 3): an RDB
  storage for several machines, with a heartbeat; a trial whose worker stops
  beating is failed and re-queued (``RetryHeartbeatStaleTrialCallback``).

Several workers on one study must not ask more trials than requested, so the
count-and-ask step runs under a lock: a file lock next to a journal or SQLite
file, a PostgreSQL advisory lock on PostgreSQL. A worker joining the study
takes its worker number under the same lock. On file storages (no
heartbeat) a RUNNING trial whose worker process on this host is gone is failed
when a worker starts a batch.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import threading
import time
import warnings
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["StorageHandle", "open_storage", "WORKER_ATTR", "REASON_ATTR", "reap_dead_trials",
           "reap_unowned_trials",
           "MAX_CALL_S"]

#: User attribute of a trial naming the worker that runs it: ``{"host", "pid", "index",
#: "sampler_seed"}``, ``index`` being the worker's number in the study (handed out by
#: the storage, :func:`tuning.study.join_study`).
WORKER_ATTR = "worker"
#: User attribute of a failed or infeasible trial: ``{"infeasible": bool, "why": str}``
#: (an infeasible failure counts as a finished trial; a lost one does not).
REASON_ATTR = "reason"

_HEARTBEAT_S = 5
_GRACE_S = 30
#: Longest evaluation call a worker on a heartbeat storage plans for [s]. The
#: compiled kernels hold the GIL, so the heartbeat thread cannot beat during a
#: call: :func:`tuning.study.run_worker` sizes its batches to stay under this,
#: a third of the grace period, and beats before and after every call.
MAX_CALL_S = _GRACE_S / 3
_CREATE_RETRIES = 5
_HELP = ("allowed: a journal file path (*.journal, *.log or journal:PATH), sqlite:///FILE, "
         "postgresql://USER@HOST[:PORT]/DB")


def _redact(url: str) -> str:
    """Return the URL with any password replaced by ``***``."""
    if "://" not in url or "@" not in url:
        return url
    scheme, rest = url.split("://", 1)
    cred, host = rest.rsplit("@", 1)
    if ":" in cred:
        cred = cred.split(":", 1)[0] + ":***"
    return f"{scheme}://{cred}@{host}"


@dataclass
class StorageHandle:
    """An Optuna storage plus how to lock it and keep its trials alive.

    Attributes
    ----------
    storage : optuna storage
        Pass to :func:`optuna.create_study`.
    kind : {"journal", "sqlite", "postgresql"}
    url : str
        What was given, password redacted (for metadata).
    lock_path : Path or None
        File lock of file storages.
    """

    storage: Any
    kind: str
    url: str
    lock_path: Path | None = None
    _rdb: Any = None

    @contextlib.contextmanager
    def lock(self, study_name: str) -> Iterator[None]:
        """Hold the study's exclusive lock (count-and-ask of one batch, a worker's joining)."""
        if self.lock_path is not None:
            with open(self.lock_path, "a+") as fh:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
                try:
                    yield
                finally:
                    fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
            return
        if self.kind == "postgresql":
            from sqlalchemy import text

            key = zlib.crc32(study_name.encode()) - 2**31
            with self._rdb.engine.connect() as conn:
                conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": key})
                try:
                    yield
                finally:
                    conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": key})
            return
        yield

    @property
    def has_heartbeat(self) -> bool:
        """Whether this storage fails trials whose worker stops beating (RDB storages)."""
        return self._rdb is not None

    def trial_ids(self, study: Any, numbers: Sequence[int]) -> list[int]:
        """Storage ids of the trials ``numbers`` of ``study`` (Optuna's public storage API).

        The heartbeat and the reaping of lost trials address a trial by its
        storage id; ``BaseStorage`` maps a study's name and a trial's number to it.
        """
        sid = self.storage.get_study_id_from_name(study.study_name)
        return [self.storage.get_trial_id_from_study_id_trial_number(sid, int(n))
                for n in numbers]

    def beat(self, trial_ids: Sequence[int]) -> None:
        """Record one heartbeat of each of ``trial_ids`` now (no-op without heartbeat).

        Called between compiled calls: a call holds the GIL, so the thread of
        :meth:`heartbeat` cannot beat during one.
        """
        if self._rdb is None:
            return
        for tid in trial_ids:
            with contextlib.suppress(Exception):  # a told trial is no longer running
                self._rdb.record_heartbeat(tid)

    @contextlib.contextmanager
    def heartbeat(self, trial_ids: Sequence[int]) -> Iterator[None]:
        """Record heartbeats of ``trial_ids`` while the block runs (RDB storages).

        A thread beats every 5 s, but only while Python code runs (the compiled
        calls hold the GIL): keep every call under :data:`MAX_CALL_S`.
        """
        if self._rdb is None or not trial_ids:
            yield
            return
        stop = threading.Event()
        ids = list(trial_ids)
        self.beat(ids)

        def beat() -> None:
            while not stop.wait(_HEARTBEAT_S):
                self.beat(ids)

        th = threading.Thread(target=beat, daemon=True)
        th.start()
        try:
            yield
        finally:
            stop.set()
            th.join()

    def fail_stale(self, study: Any) -> None:
        """Fail (and re-queue, on RDB) the trials of workers that are gone.

        Call it holding :meth:`lock`: a worker asks its trials and writes their owner
        under that lock, so a RUNNING trial with no owner then is one whose worker died
        in between (it would otherwise count as running forever).
        """
        reap_unowned_trials(study, self.storage)
        if self._rdb is not None:
            import optuna

            optuna.storages.fail_stale_trials(study)
        else:
            reap_dead_trials(study, self.storage)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _fail_lost(study: Any, storage: Any, number: int, why: str) -> bool:
    """Fail trial ``number`` of ``study`` as lost (not counted); False if it had finished.

    Another process's trial is reached through the storage (Optuna's public
    ``BaseStorage`` methods), by the id the storage gives its number.
    """
    import optuna

    sid = storage.get_study_id_from_name(study.study_name)
    tid = storage.get_trial_id_from_study_id_trial_number(sid, int(number))
    with contextlib.suppress(optuna.exceptions.UpdateFinishedTrialError):
        storage.set_trial_user_attr(tid, REASON_ATTR, {"infeasible": False, "why": why})
        storage.set_trial_state_values(tid, state=optuna.trial.TrialState.FAIL)
        return True
    return False


def reap_unowned_trials(study: Any, storage: Any) -> list[int]:
    """Fail the RUNNING trials that have no owner; return their numbers.

    Only safe under the storage lock (see :meth:`StorageHandle.fail_stale`).

    Parameters
    ----------
    study : optuna.Study
    storage : optuna storage
        The study's storage (``StorageHandle.storage``).
    """
    import optuna

    return [t.number for t in study.get_trials(deepcopy=False,
                                               states=(optuna.trial.TrialState.RUNNING,))
            if not isinstance(t.user_attrs.get(WORKER_ATTR), dict)
            and _fail_lost(study, storage, t.number, "its worker exited between asking the "
                                                     "trial and recording itself as the owner")]


def reap_dead_trials(study: Any, storage: Any) -> list[int]:
    """Fail the RUNNING trials whose worker on this host has exited; return their numbers.

    Parameters are those of :func:`reap_unowned_trials`.
    """
    import optuna

    host = socket.gethostname()
    out = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        w = t.user_attrs.get(WORKER_ATTR)
        if not isinstance(w, dict) or w.get("host") != host:
            continue
        pid = int(w.get("pid", -1))
        if pid == os.getpid() or _pid_alive(pid):
            continue
        if _fail_lost(study, storage, t.number, f"worker pid {pid} on {host} exited"):
            out.append(t.number)
    return out


def _journal_backend(path: str) -> Any:
    """Return a journal file backend like Optuna's, appending without an ``fsync`` per record.

    Every storage call (each parameter, attribute and state of a trial) is one
    appended record, and Optuna's ``JournalFileBackend`` ``fsync``s each
    (milliseconds per record on a local disk, 100+ ms per trial). This backend reads with
    Optuna's (``read_logs``) and appends the same JSON lines under the same
    ``JournalFileOpenLock`` (so other processes using Optuna's backend on the
    file stay in step), without the ``fsync``: a killed or interrupted worker
    still loses nothing it wrote (the records are in the kernel's page cache);
    only a crash of the machine itself can drop the last records. Public
    Optuna API only (``BaseJournalBackend``, ``JournalFileBackend.read_logs``,
    ``JournalFileOpenLock.acquire/release``).
    """
    from optuna.storages.journal import (
        BaseJournalBackend,
        JournalFileBackend,
        JournalFileOpenLock,
    )

    class _Backend(BaseJournalBackend):
        def __init__(self, file_path: str) -> None:
            self.path = file_path
            self.lock = JournalFileOpenLock(file_path)
            self.reader = JournalFileBackend(file_path, lock_obj=JournalFileOpenLock(file_path))

        def read_logs(self, log_number_from: int) -> Any:
            return self.reader.read_logs(log_number_from)

        def append_logs(self, logs: list[dict[str, Any]]) -> None:
            text = "\n".join(json.dumps(log, separators=(",", ":")) for log in logs) + "\n"
            self.lock.acquire()
            try:
                with open(self.path, "ab") as f:
                    f.write(text.encode("utf-8"))
                    f.flush()
            finally:
                self.lock.release()

    return _Backend(path)


def _check_parent(path: Path, url: str) -> None:
    """Refuse a storage file whose directory does not exist (nothing is created for it)."""
    if not path.parent.is_dir():
        raise ValueError(f"directory {str(path.parent)!r} of storage {url!r} does not exist; "
                         "create it first or give a file in an existing directory")


def _rdb(url: str, **kwargs: Any) -> Any:
    """Optuna's ``RDBStorage(url, **kwargs)`` without its experimental-feature warnings."""
    import optuna

    with warnings.catch_warnings():  # heartbeat_interval is experimental: no news to a user
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RDBStorage(url, **kwargs)


def _journal(path: Path, url: str, create_dir: bool = False) -> StorageHandle:
    from optuna.storages import JournalStorage

    if path.exists() and path.is_dir():
        raise ValueError(f"journal storage {str(path)!r} is a directory")
    if create_dir:  # the default journal, in --out
        path.parent.mkdir(parents=True, exist_ok=True)
    _check_parent(path, url)
    backend = _journal_backend(str(path))
    return StorageHandle(JournalStorage(backend), "journal", url,
                         Path(str(path) + ".ztt-lock"))


def _connect_error(url: str, exc: BaseException) -> ValueError:
    msg = str(getattr(exc, "orig", None) or exc).strip().splitlines()
    first = msg[0] if msg else type(exc).__name__
    return ValueError(f"cannot open storage {_redact(url)!r}: {first}")


def open_storage(url: str | None, out_dir: str | Path) -> StorageHandle:
    """Open the storage named by ``url`` (default: a journal file in ``out_dir``).

    Raises
    ------
    ValueError
        On a malformed URL (the message lists the accepted forms) or a
        database that cannot be reached (one line, the driver's reason).
    """
    if url is None or url == "":
        return _journal(Path(out_dir) / "study.journal", str(Path(out_dir) / "study.journal"),
                        create_dir=True)
    url = str(url)
    if url.startswith("journal:"):
        rest = url[len("journal:"):]
        if rest.startswith("//"):
            rest = rest[2:]
        if not rest:
            raise ValueError(f"malformed storage URL {url!r}: no journal path; {_HELP}")
        return _journal(Path(rest), url)
    if "://" not in url:
        if url.endswith((".journal", ".log")):
            return _journal(Path(url), url)
        raise ValueError(f"malformed storage URL {url!r}; {_HELP}")
    scheme = url.split("://", 1)[0].lower()
    import optuna
    import sqlalchemy.exc

    with warnings.catch_warnings():  # experimental in optuna; a warning is no news to a user
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        retry = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=3)
    if scheme == "sqlite":
        path = url[len("sqlite:///"):] if url.startswith("sqlite:///") else ""
        if not path:
            raise ValueError(f"malformed storage URL {url!r}: sqlite needs sqlite:///FILE; "
                             f"{_HELP}")
        _check_parent(Path(path), url)
        try:
            rdb = _rdb(url, heartbeat_interval=_HEARTBEAT_S,
                                             grace_period=_GRACE_S,
                                             heartbeat_stale_trial_callback=retry)
        except (sqlalchemy.exc.SQLAlchemyError, OSError) as exc:
            raise _connect_error(url, exc) from None
        return StorageHandle(rdb, "sqlite", url, Path(path + ".ztt-lock"), rdb)
    if scheme in ("postgresql", "postgres", "postgresql+psycopg"):
        rest = url.split("://", 1)[1]
        if not rest or rest.startswith("/") and "host=" not in rest:
            raise ValueError(f"malformed storage URL {_redact(url)!r}: no host; {_HELP}")
        full = "postgresql+psycopg://" + rest
        for attempt in range(_CREATE_RETRIES):
            try:
                rdb = _rdb(
                    full, engine_kwargs={"connect_args": {"connect_timeout": 5},
                                         "pool_pre_ping": True},
                    heartbeat_interval=_HEARTBEAT_S, grace_period=_GRACE_S,
                    heartbeat_stale_trial_callback=retry)
                break
            except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError) as exc:
                # two workers creating Optuna's tables at once: one wins, the other retries
                if attempt == _CREATE_RETRIES - 1:
                    raise _connect_error(url, exc) from None
                time.sleep(0.5 * (attempt + 1))
            except (sqlalchemy.exc.SQLAlchemyError, OSError, ValueError) as exc:
                raise _connect_error(url, exc) from None
        return StorageHandle(rdb, "postgresql", _redact(url), None, rdb)
    raise ValueError(f"malformed storage URL {_redact(url)!r}: unknown scheme {scheme!r}; "
                     f"{_HELP}")
