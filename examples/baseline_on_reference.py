"""Run the paper's three controllers on a reference and plot their tracking error.

What it shows
-------------
``baselines.simulate`` runs one controller on one reference on the simulated
stage (10 kHz, every sample recorded) and returns the pose, the effort and
the paper's metrics over the path proper. The script tracks the star with
PID, SMC and SMC-NDO (the paper's Table 2 gains), prints each one's
measured- and true-pose RMSE per axis (µm for Z, µrad for θx and θy) and
writes ``baseline_error.png``: the true-pose error of each controller against
time.

Run it::

    python examples/baseline_on_reference.py --quick --out results/examples

``--quick`` uses a 2 s star instead of the default 20 s one.
"""

import argparse
from pathlib import Path

import matplotlib.pyplot as plt

from baselines import make_controller, simulate
from ztt_env import StageParams
from ztt_env.references import make_reference

plt.switch_backend("agg")  # files only, no window

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="a 2 s star (default 20 s)")
parser.add_argument("--out", default="results/examples", help="directory of the figure")
parser.add_argument("--reference", default="star", help="star, logo, spiral, sine, ...")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

# 1. The reference: (n_steps, 3) pose in SI (m, rad, rad), 0.5 s lead-in and 0.2 s dwell first.
ref = make_reference(args.reference, duration=2.0 if args.quick else None)
print(f"{ref!r}; the metrics cover samples {ref.metric_start} to {ref.n_steps - 1}")

# 2. One closed-loop run per controller, same plant, same sensor-noise seed.
params = StageParams()
runs = {name: simulate(ref, make_controller(name), params, seed=0)
        for name in ("pid", "smc", "smc_ndo")}

# 3. The metrics: SI inside, µm / µrad in TrackingMetrics.to_dict().
print(f"{'controller':10s} {'pose':9s} {'Z [um]':>9s} {'θx [urad]':>10s} {'θy [urad]':>10s}")
for name, res in runs.items():
    m = res.metrics.to_dict()
    for pose in ("measured", "true"):
        r = m[f"rmse_{pose}"]
        print(f"{name:10s} {pose:9s} {r['Z']:9.4f} {r['theta_x']:10.4f} {r['theta_y']:10.4f}")

# 4. The true-pose error against time, one panel per axis.
fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
labels = ("Z error [µm]", "θx error [µrad]", "θy error [µrad]")
for name, res in runs.items():
    for ax in range(3):
        axes[ax].plot(res.t, res.error_true[:, ax] * 1e6, lw=0.7, label=name)
for ax in range(3):
    axes[ax].set_ylabel(labels[ax])
    axes[ax].axvline(ref.t[ref.metric_start], color="grey", ls=":", lw=0.8)
axes[0].legend(loc="upper right", fontsize=8)
axes[0].set_title(f"{ref.name}: true-pose error (dotted line: start of the path proper)")
axes[-1].set_xlabel("t [s]")
fig.tight_layout()
fig.savefig(out / "baseline_error.png", dpi=110)
print(f"wrote {out / 'baseline_error.png'}")
