"""The in-loop fit of the linear residual law and the linear agent on disk."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.config import AgentConfig, law_from_record
from agents.least_squares import DIAGONAL_FLOOR, LM_DAMPING, damped_step, gauss_newton_step
from agents.linear.agent import LINEAR_FILE, lookahead_offsets
from agents.linear.fit import fit_linear_residual
from agents.linear.train import train_linear
from baselines import LinearResidual, make_controller, simulate
from baselines import linear_kernels as K
from ztt_env.params import StageParams
from ztt_env.protocol import random_references, reference_seeds, training_plants


def _curves(split: str, n: int, duration: float = 0.3) -> list:
    return random_references(split, reference_seeds(split, n, seed=0), duration=duration)


def test_damped_step_is_the_least_squares_solution() -> None:
    """The fits' step without ridge or damping against numpy's lstsq on the stacked,
    weighted system."""
    rng = np.random.default_rng(0)
    errors, columns, weights = [], [], []
    for _ in range(3):
        n = 50
        errors.append(rng.normal(size=(n, 3)))
        columns.append([rng.normal(size=(n, 3)) for _ in range(4)])
        weights.append(rng.uniform(0.5, 2.0, 3))
    x = damped_step(errors, columns, weights)
    a = np.concatenate([np.stack([c * np.sqrt(w) for c in cols], -1).reshape(-1, 4)
                        for cols, w in zip(columns, weights, strict=True)])
    b = np.concatenate([(e * np.sqrt(w)).reshape(-1) for e, w in
                        zip(errors, weights, strict=True)])
    want, *_ = np.linalg.lstsq(a, -b, rcond=None)
    np.testing.assert_allclose(x, want, rtol=1e-10, atol=1e-12)


def test_a_step_summed_curve_by_curve_is_the_same_step() -> None:
    """On an affine error model e_i(θ) = e0_i + J_i θ (exact finite differences), the
    Gauss-Newton step summed one curve at a time equals the one of every curve at once, and
    both are the damped least-squares solution built with numpy."""
    rng = np.random.default_rng(1)
    n_par, n = 5, 40
    e0 = [rng.normal(size=(n, 3)) for _ in range(4)]
    jac = [rng.normal(size=(n, 3, n_par)) for _ in range(4)]
    weights = [rng.uniform(0.5, 2.0, 3) for _ in range(4)]

    def errors_of(thetas):
        return [[e + j @ t for e, j in zip(e0, jac, strict=True)] for t in thetas]

    def curve_by_curve(thetas, take):
        for i, (e, j) in enumerate(zip(e0, jac, strict=True)):
            take(i, [e + j @ t for t in thetas])

    theta, delta = np.zeros(n_par), np.full(n_par, 0.1)
    live = np.arange(n_par)
    errs = errors_of([theta])[0]
    whole = gauss_newton_step(errors_of, theta, delta, live, errs, weights)
    streamed = gauss_newton_step(errors_of, theta, delta, live, errs, weights,
                                 curve_by_curve=curve_by_curve)
    np.testing.assert_array_equal(whole.theta, streamed.theta)
    a = np.concatenate([(j * np.sqrt(w)[:, None]).reshape(-1, n_par)
                        for j, w in zip(jac, weights, strict=True)])
    b = np.concatenate([(e * np.sqrt(w)).reshape(-1) for e, w in zip(e0, weights, strict=True)])
    ata = a.T @ a
    reg = LM_DAMPING * np.diag(np.diag(ata)) + DIAGONAL_FLOOR * np.diag(ata).max() * np.eye(n_par)
    step = np.linalg.solve(ata + reg, -a.T @ b)
    np.testing.assert_allclose(streamed.theta, whole.fraction * step, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("hysteresis", [False, True])
def test_fit_lowers_the_training_error_as_simulate_measures_it(hysteresis: bool) -> None:
    """The ratio the fit reports for its law equals the one recomputed from plain ``simulate``
    runs of that law (an independent path: one run per call, its own noise stream), and it
    is below the base's 1.0; every kept step (the nominal inverse's start included) lowered
    the objective."""
    refs = _curves("train", 3)
    plants = list(training_plants(3, seed=0))
    base = make_controller("smc_ndo")
    fit = fit_linear_residual(base, refs, plants, [0, 1, 2], scale=(1.0, 63.0, 2.55),
                              lookahead=(100, 200, 300), iters=2, hysteresis=hysteresis)
    assert bool(np.any(fit.law.hysteresis != 0.0)) == hysteresis
    assert isinstance(fit.law, LinearResidual) and fit.law.base is base
    ms = []
    for ref, p, s in zip(refs, plants, (0, 1, 2), strict=True):
        w = slice(ref.metric_start, None)
        e = (simulate(ref, fit.law, p, seed=s).q_true - ref.pos)[w]
        e0 = (simulate(ref, base, p, seed=s).q_true - ref.pos)[w]
        ms.append(np.mean(e * e, axis=0) / np.mean(e0 * e0, axis=0))
    np.testing.assert_allclose(np.sqrt(np.mean(ms, axis=0)), fit.ratio[-1], rtol=1e-9)
    objective = [np.mean(np.square(r)) for r in fit.ratio]
    assert objective[0] == pytest.approx(1.0) and len(objective) >= 2
    assert all(b < a for a, b in zip(objective, objective[1:], strict=False))


def test_the_fit_generalises_to_validation_curves() -> None:
    """The law fitted on training curves also lowers the error on curves of the validation
    split it never saw, with other noise seeds (mean over axes and curves)."""
    plant = StageParams()
    base = make_controller("smc_ndo")
    fit = fit_linear_residual(base, _curves("train", 4, 0.5), [plant] * 4, [0, 1, 2, 3],
                              scale=(1.0, 63.0, 2.55), lookahead=(100, 200, 300), iters=2)
    ratios = [simulate(r, fit.law, plant, seed=9).metrics.rmse_true
              / simulate(r, base, plant, seed=9).metrics.rmse_true
              for r in _curves("validation", 3, 0.5)]
    assert np.mean(ratios) < 0.9, ratios


def test_train_linear_writes_an_agent_that_reloads_and_runs_compiled(tmp_path: Path) -> None:
    from agents.rollout import simulate_agent, simulate_agent_batch
    from agents.store import load_agent

    cfg = AgentConfig(algo="linear", episode_duration=0.3, val_curves=1,
                      hyper={"init_curves": 2, "init_iters": 1})
    rec = train_linear(cfg, tmp_path, log=lambda s: None)
    doc = json.loads((tmp_path / LINEAR_FILE).read_text())
    assert doc["record"]["best"]["admissible"] and rec["validation"][0]["stage"] == "linear"
    agent = load_agent(tmp_path)
    assert agent.law.lookahead == lookahead_offsets(cfg) == tuple(range(10, 90, 10))  # 1-8 ms
    np.testing.assert_array_equal(agent.law.weights, doc["law"]["weights"])
    ref = _curves("validation", 1)[0]
    want = simulate(ref, agent.law, seed=4)
    got = simulate_agent(agent, ref, seed=4)
    assert np.array_equal(got.q_true, want.q_true) and got.controller == "smc_ndo+linear"
    batch = simulate_agent_batch(agent, [ref, ref], [StageParams()] * 2, [4, 5])
    np.testing.assert_array_equal(batch.rmse_true[0], want.metrics.rmse_true)
    assert not np.array_equal(batch.rmse_true[0], batch.rmse_true[1])


def test_cli_train_defaults_to_the_linear_agent(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from ztt.cli import main

    out = tmp_path / "a"
    argv = ["train", "--out", str(out), "--seed", "3"]
    assert main([*argv, "--resume"]) == 2
    assert "--resume" in capsys.readouterr().err
    (out / "x").parent.mkdir(parents=True)
    (out / "x").write_text("")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ztt: error:") and "--force" in err and len(err.splitlines()) == 1


#: Loads and runs a linear agent written to ``argv[1]``; prints the torch and SB3 modules
#: it loaded.
NO_TORCH = """
import sys
from pathlib import Path
import numpy as np
import agents, agents.config, agents.linear.agent, agents.linear.fit, agents.linear.train
from agents.config import AgentConfig
from agents.least_squares import damped_step
from agents.linear.agent import LinearAgent, lookahead_offsets, save_linear_agent
from baselines import LinearResidual
from ztt_env.references import make_reference
cfg = AgentConfig(algo="linear")
w = np.zeros((3, 5 + cfg.lookahead[0]))
w[:, 5] = 0.1
law = LinearResidual(cfg.controller(), w, 1.0, lookahead_offsets(cfg), "tanh")
save_linear_agent(Path(sys.argv[1]), LinearAgent(law, cfg))
agent = agents.load_agent(sys.argv[1])
assert isinstance(agent, LinearAgent), type(agent)
agents.simulate_agent(agent, make_reference("star", duration=0.05), seed=0)
print(sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "stable_baselines3")))
"""


def test_a_linear_agent_loads_and_runs_without_torch(tmp_path: Path) -> None:
    """``import agents``, the linear room and ``agents.load_agent`` of a linear agent, then a
    run of it, load neither torch nor stable-baselines3 (a fresh interpreter checks)."""
    r = subprocess.run([sys.executable, "-c", NO_TORCH, str(tmp_path)], capture_output=True,
                       text=True, check=False, cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "[]"


def test_residual_scale_follows_the_envs_rule() -> None:
    """The config takes the bound the env takes: 1 or 3 finite values >= 0 (0: that axis
    has no residual), and refuses what the env refuses."""
    from ztt_env.envs import ZTTStageEnv

    assert AgentConfig(residual_scale=0.5).residual_scale == (0.5, 0.5, 0.5)
    assert AgentConfig(residual_scale=(0.0, 1.0, 2.0)).residual_scale == (0.0, 1.0, 2.0)
    assert ZTTStageEnv(residual_scale=(0.0, 1.0, 2.0)).config.residual_scale == (0.0, 1.0, 2.0)
    for bad in ((1.0, -1.0, 1.0), (1.0, 2.0), float("nan")):
        with pytest.raises(ValueError, match="residual_scale="):
            AgentConfig(residual_scale=bad)
        with pytest.raises(ValueError, match="residual_scale="):
            ZTTStageEnv(residual_scale=bad)


def test_the_shipped_agent_reproduces_its_validation_score() -> None:
    """The shipped default agent is a linear law of the compiled loop (float64, no torch):
    its validation score, run again here, is the one its file records (1e-9: the same
    arithmetic on any CPU), and it does not hurt its base on any axis of any band."""
    from agents.store import load_agent
    from agents.validation import LIMIT, Validator

    agent = load_agent("default")
    assert agent.name.endswith("+linear")
    best = agent.record["best"]
    s = Validator(agent.config).score(agent)
    np.testing.assert_allclose(s["score"], best["score"], rtol=1e-9)
    assert s["admissible"] and all(a <= LIMIT for axes in s["axes"].values() for a in axes)


def test_bench_runs_the_shipped_linear_agent(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """``ztt bench --agent default`` takes the linear agent: its rows beside the base's."""
    from ztt.cli import main

    assert main(["bench", "--quick", "--experiments", "tracking", "--references", "star",
                 "--controllers", "smc_ndo", "--agent", "default", "--no-figures",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "smc_ndo+linear" in out and "Residual agents beside their base controller" in out


def test_an_agent_file_builds_its_base_from_its_own_gains(tmp_path: Path) -> None:
    """A linear agent whose law was fitted over gains other than the current defaults (its
    config leaves the gains to the defaults) loads with the gains its file records; a file
    whose law and config name different bases does not load."""
    from agents.linear.agent import LinearAgent, load_linear_agent, save_linear_agent

    cfg = AgentConfig(algo="linear", base="smc_ndo", lookahead=(2, 10))
    assert cfg.gains is None
    gains = {"lambda_p": 40.0, "lambda_i": 1.1e7, "lambda_d": 90.0, "a1": 2.0, "a2": 0.5,
             "l": 120.0}
    base = make_controller("smc_ndo", gains)
    assert base.gains != cfg.controller().gains  # not the defaults
    offsets = lookahead_offsets(cfg)
    law = LinearResidual(base, np.full((3, 5 + len(offsets)), 0.01), (1.0, 63.0, 2.55),
                         offsets)
    save_linear_agent(tmp_path, LinearAgent(law, cfg))
    loaded = load_linear_agent(tmp_path).law
    assert loaded.base.name == "smc_ndo" and loaded.base.gains == base.gains
    np.testing.assert_array_equal(loaded.pack(), law.pack())
    np.testing.assert_array_equal(loaded.pack_residual(), law.pack_residual())
    doc = json.loads((tmp_path / LINEAR_FILE).read_text())
    doc["law"]["base"] = "smc"
    (tmp_path / LINEAR_FILE).write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="the law's base 'smc' is not the config's"):
        load_linear_agent(tmp_path)


def test_a_base_law_is_the_base_an_sb3_learner_starts_on() -> None:
    """``AgentConfig.base_law``: the config's controller is that law (the same run as the law
    rebuilt from its record), and a law over another base, or one for the linear agent,
    is refused with the reason."""
    law = LinearResidual(make_controller("smc_ndo"), np.full((3, 8), 0.01), (1.0, 63.0, 2.55),
                         (10, 20, 30), hysteresis=np.full((3, 2), 0.05))
    rec = law.to_dict()
    cfg = AgentConfig(algo="sac", base_law=rec, gains=rec["gains"])
    ctrl = cfg.controller()
    assert isinstance(ctrl, LinearResidual)
    ref = _curves("train", 1)[0]
    a, b = simulate(ref, ctrl, seed=1), simulate(ref, law, seed=1)
    assert np.array_equal(a.q_true, b.q_true)
    with pytest.raises(ValueError, match="base_law's base 'smc_ndo' is not the config's"):
        AgentConfig(algo="sac", base="pid", base_law=law.to_dict())
    with pytest.raises(ValueError, match="base_law is the base of an SB3 learner"):
        AgentConfig(algo="linear", base_law=rec, gains=rec["gains"])
    with pytest.raises(ValueError, match="base_law's gains are not the config's gains"):
        AgentConfig(algo="sac", base_law=rec)


def test_a_law_recorded_without_the_hysteresis_inputs_loads_without_them() -> None:
    """A law's record from before the hysteresis inputs (no ``hysteresis`` keys) loads with
    zero hysteresis weights and runs as the law it records; its config reads as a fit
    without the inputs."""
    law = LinearResidual(make_controller("smc_ndo"), np.full((3, 8), 0.01), (1.0, 63.0, 2.55),
                         (10, 20, 30))
    rec = {k: v for k, v in law.to_dict().items()
           if k not in ("hysteresis", "hysteresis_cutoff")}
    old = law_from_record(rec)
    assert not np.any(old.hysteresis) and old.pack_residual()[K.R_HYST] == 0.0
    ref = _curves("train", 1)[0]
    assert np.array_equal(simulate(ref, old, seed=2).q_true, simulate(ref, law, seed=2).q_true)
    cfg = {k: v for k, v in AgentConfig(algo="linear").to_dict().items() if k != "hysteresis"}
    assert AgentConfig.from_dict(cfg).hysteresis is False


def test_the_shipped_agent_reproduces_its_recorded_validation() -> None:
    """The shipped agent (``agents/data/default/linear.json``) scores on the validation curves
    what its file records (``record["best"]``, written by ``ztt train`` when it chose it).

    The agent's law runs in the compiled float64 loop, so the run is the recorded one up to
    rounding: measured 2e-11 relative on the development machine; another CPU's rounding
    moves a score far less than the 1e-6 allowed, while another agent or base differs in
    the second decimal.
    """
    from agents.store import default_agent_path, load_agent
    from agents.validation import Validator

    assert (default_agent_path() / LINEAR_FILE).is_file()
    agent = load_agent("default")
    want = agent.record["best"]
    validator = Validator(agent.config)
    got = validator.score(agent)
    for group in validator.groups:
        assert got[group] == pytest.approx(want[group], rel=1e-6), group
        assert got["axes"][group] == pytest.approx(want["axes"][group], rel=1e-6), group
    assert got["score"] == pytest.approx(want["score"], rel=1e-6)
    assert got["admissible"] is want["admissible"] is True
