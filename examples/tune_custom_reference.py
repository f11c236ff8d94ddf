"""Tune SMC-NDO's gains for a trajectory of your own, given as a CSV file.

What it shows
-------------
A CSV with the columns ``t`` [s], ``Z_um``, ``theta_x_urad``, ``theta_y_urad``
becomes a reference through :func:`ztt_env.references.load_reference` (a C2
spline to 10 kHz, 0.5 s lead-in and 0.2 s dwell in front). ``ztt tune`` tunes
on random curves; for one trajectory the script builds the tuner's objective
(:class:`tuning.objective.Objective`: true-pose RMSE over the paper gains',
mean over axes and plants, 1.0 = the paper) on it and a few plants (nominal
and randomised training plants), and runs Optuna's TPE by ask and tell, the
paper's gains as trial 0. It prints the paper's and the tuned gains' RMSE on
the nominal plant with a noise seed the tuning never used, and the tuned
gains, and writes ``figure8.csv`` and ``tuned_error.png``.

Run it::

    python examples/tune_custom_reference.py --quick

``--quick``: 16 trials, 2 plants, 1 s path; default 200 trials, 8 plants, 4 s.
"""

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import optuna

from baselines import make_controller, simulate
from tuning.objective import Objective, ReferenceSet
from tuning.space import default_space
from ztt_env.protocol import training_plants
from ztt_env.references import load_reference

plt.switch_backend("agg")  # files only, no window

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="16 trials, 2 plants, 1 s path")
parser.add_argument("--out", default="results/examples", help="directory of CSV and figure")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
n_trials, n_plants, T = (16, 2, 1.0) if args.quick else (200, 8, 4.0)

# 1. A figure eight in (θx, θy) with a Z lift, at rest at both ends, sampled at 200 Hz.
t = np.linspace(0.0, T, int(200 * T) + 1)
s = t / T - np.sin(2 * np.pi * t / T) / (2 * np.pi)  # time warp: zero speed at both ends
rows = np.column_stack([t, 3.0 * (1 - np.cos(2 * np.pi * s)),  # Z [µm]
                        150.0 * np.sin(2 * np.pi * s), 80.0 * np.sin(4 * np.pi * s)])
np.savetxt(out / "figure8.csv", rows, delimiter=",", comments="",
           header="t,Z_um,theta_x_urad,theta_y_urad")
ref = load_reference(out / "figure8.csv")
print(f"{ref!r} from {out / 'figure8.csv'}")

# 2. The objective on that one curve × n_plants plants, each run with its own noise seed.
space = default_space("smc_ndo")
plants = training_plants(n_plants, seed=0)
refset = ReferenceSet("train", [ref], plants, np.arange(n_plants).reshape(1, n_plants))
objective = Objective(space, refset)

# 3. Ask and tell, 8 trials per compiled call; an infeasible trial scores 1000.
optuna.logging.set_verbosity(optuna.logging.WARNING)
study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0, multivariate=True))
study.enqueue_trial(space.params_from_gains(space.paper_gains()))
for _ in range(n_trials // 8):
    trials = [study.ask() for _ in range(8)]
    for trial, o in zip(trials, objective([space.suggest(tr) for tr in trials]), strict=True):
        study.tell(trial, o.score if o.feasible else 1e3)
print(f"{len(study.trials)} trials; best score {study.best_value:.3f} (1.0 = the paper's gains)")

# 4. Paper vs tuned on the nominal plant, noise seed 99 (not used above).
tuned = space.gains_from_params(study.best_params)
runs = {"paper": simulate(ref, make_controller("smc_ndo"), seed=99),
        "tuned": simulate(ref, make_controller("smc_ndo", tuned), seed=99)}
for name, res in runs.items():
    r = res.metrics.to_dict()["rmse_true"]
    print(f"{name}: true-pose RMSE Z {r['Z']:.4f} um, θx {r['theta_x']:.3f} urad, "
          f"θy {r['theta_y']:.3f} urad")
print("tuned gains (Z, θx, θy):")
for k, v in tuned.items():
    print(f"  {k:9s}" + "".join(f"{x:11.4g}" for x in v))

fig, ax = plt.subplots(figsize=(8, 3.5), layout="tight")
for name, res in runs.items():
    ax.plot(res.t, res.error_true[:, 1] * 1e6, lw=0.7, label=f"{name} gains")
ax.set(xlabel="t [s]", ylabel="θx error [µrad]", title="figure eight from CSV: SMC-NDO")
ax.legend(fontsize=8)
fig.savefig(out / "tuned_error.png", dpi=110)
print(f"wrote {out / 'tuned_error.png'}")
