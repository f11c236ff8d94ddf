"""``ztt train --force`` leaves no file of an earlier agent beside the new one."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.train_dir import TRAIN_DIRS, TRAIN_FILES, clear_train_outputs, train_outputs


def _earlier_sb3_agent(d: Path) -> None:
    d.mkdir(parents=True, exist_ok=True)
    for name in ("agent.json", "model.zip", "run.json", "validation.json", "validation.png"):
        (d / name).write_text("old")
    (d / "checkpoint").mkdir()
    (d / "checkpoint" / "model.zip").write_text("old")
    (d / "tb").mkdir()
    (d / "tb" / "events").write_text("old")
    (d / "notes.txt").write_text("mine")  # not a file of ztt train


def test_the_lists_name_what_both_kinds_write() -> None:
    pytest.importorskip("stable_baselines3")
    from agents.linear.agent import LINEAR_FILE
    from agents.rl.agent import AGENT_FILE, MODEL_FILE
    from agents.rl.runs import (
        CHECKPOINT,
        RUN_FILE,
        TENSORBOARD_DIR,
        VALIDATION_FIGURE,
        VALIDATION_FILE,
    )

    assert {LINEAR_FILE, AGENT_FILE, MODEL_FILE, RUN_FILE, VALIDATION_FILE,
            VALIDATION_FIGURE} <= set(TRAIN_FILES)
    assert {CHECKPOINT, TENSORBOARD_DIR} == set(TRAIN_DIRS)


def test_clear_keeps_other_files(tmp_path: Path) -> None:
    _earlier_sb3_agent(tmp_path)
    assert len(train_outputs(tmp_path)) == 7
    clear_train_outputs(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_linear_force_removes_an_earlier_sb3_agent(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    import agents.linear.train as linear_train
    from ztt.cli import main

    out = tmp_path / "a"
    _earlier_sb3_agent(out)

    def fake_fit(cfg, out_dir, *, log, command=None):  # the fit itself takes minutes
        (Path(out_dir) / "linear.json").write_text("new")
        return {"best": {"score": 0.5, "stage": "linear"}, "wall_s": 0.0}

    monkeypatch.setattr(linear_train, "train_linear", fake_fit)
    assert main(["train", "--out", str(out)]) == 2  # not empty, no --force
    assert "--force" in capsys.readouterr().err
    assert main(["train", "--force", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["linear.json", "notes.txt"]


def test_sb3_force_removes_an_earlier_linear_agent(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from agents.rl.runs import prepare_out

    (tmp_path / "linear.json").write_text("old")  # load_agent would read it first
    (tmp_path / "notes.txt").write_text("mine")
    prepare_out(tmp_path, force=True, resume=False)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
