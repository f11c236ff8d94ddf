"""A twin of a stage, the whole round trip: design, play, record, identify, use.

What it shows
-------------
A randomised plant stands for "your stage". The script writes the identification
experiment (``ztt_env.twin.design``), plays it open loop and records the probes as the CSV
a real stage would give (``ztt_env.twin.records``), fits a twin to that file
(``ztt_env.twin.identify``), prints its parameters beside the stage's, and compares the
tuned SMC-NDO's true-pose RMSE on a spiral at x20 in the twin and on the stage. It writes
``twin_validation.png``: the validation segment, which the fit never saw. From the command
line: ``ztt identify --design``, ``ztt simulate``, ``ztt identify RUN.csv`` (docs/twin.md).

Run it::

    python examples/twin_round_trip.py --quick

``--quick``: the shortest experiment (15 s of stage time); default 30 s.
"""

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from baselines import make_controller, simulate_batch
from baselines.gains_file import read_gains_file
from ztt_env import RandomizationSpec, StageParams
from ztt_env.calibration import calibrated_reference
from ztt_env.plant import simulate_open_loop
from ztt_env.twin.design import design_experiment
from ztt_env.twin.identify import identify
from ztt_env.twin.records import Record, read_record, volts_to_effort, write_record

plt.switch_backend("agg")  # files only, no window

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="the 15 s experiment")
parser.add_argument("--out", default="results/examples", help="directory of the files")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

# "your stage": a plant drawn from a spec wider than the test plants'
stage = StageParams().randomize(5011, RandomizationSpec(
    omega_rel=0.2, zeta_rel=0.3, gain_rel=0.2, bouc_wen_rel=0.3, coupling_abs=0.08))

# 1. the experiment: actuator voltages, bias included (what you play on the hardware)
exp = design_experiment(15.0 if args.quick else 30.0)
write_record(out / "design.csv", Record(t=exp.t, volts=exp.volts))

# 2. play it open loop and record the probes (on hardware: your data acquisition)
played = read_record(out / "design.csv")
res = simulate_open_loop(volts_to_effort(played.volts, stage), stage, seed=1)
write_record(out / "run.csv", Record(t=played.t, volts=played.volts, pose=res.q_meas[0]))

# 3. fit a twin to the recording
idf = identify(read_record(out / "run.csv", need=("volts", "pose")), log=print)
twin = idf.twin
print("warnings:", idf.warnings or "none")
for name in ("omega", "zeta", "dc_gain", "bw_alpha", "bw_beta", "bw_gamma", "noise_std"):
    print(f"{name:10s} stage {np.round(getattr(stage, name), 10)}, twin "
          f"{np.round(getattr(twin, name), 10)}")
print("fit on the validation segment [%]:",
      {k: round(v, 3) for k, v in idf.fit_pct["validation"].items()})

# 4. use it: the twin predicts what a controller does on the stage
name, gains = read_gains_file("default")
ctrl = make_controller(name, gains=gains)
ref = calibrated_reference("spiral", speed=20.0)
on_stage = simulate_batch(ref, ctrl, stage, seeds=[0, 1, 2]).rmse_true.mean(0)
in_twin = simulate_batch(ref, ctrl, twin, seeds=[3, 4, 5]).rmse_true.mean(0)
print("tuned SMC-NDO, spiral x20, true-pose RMSE [µm, µrad, µrad]: stage",
      np.round(on_stage * 1e6, 5), "twin", np.round(in_twin * 1e6, 5))

fit = idf.fit
a, b = fit.bounds["validation"]
fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
for i, label in enumerate(("Z [µm]", "θx [µrad]", "θy [µrad]")):
    axs[i].plot(exp.t[a:b], fit.data[a:b, i] * 1e6, lw=0.7, label="stage (measured)")
    axs[i].plot(exp.t[a:b], fit.model[a:b, i] * 1e6, lw=0.7, ls="--", color="k", label="twin")
    axs[i].set_ylabel(label)
axs[0].legend()
axs[0].set_title("validation segment: never fitted")
axs[-1].set_xlabel("t [s]")
fig.tight_layout()
fig.savefig(out / "twin_validation.png", dpi=110)
print(f"wrote {out / 'twin_validation.png'}")
