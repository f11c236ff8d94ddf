"""Compare the nominal plant with randomised ones: their parameters and how PID and SMC-NDO fare.

What it shows
-------------
:class:`ztt_env.StageParams` holds the plant (modal frequencies and damping,
static gains, Bouc–Wen hysteresis, coupling, probe noise, ...);
``StageParams().randomize(seed)`` draws a perturbed copy from
:class:`ztt_env.RandomizationSpec` (±10 % on the modal and hysteresis
parameters, new off-diagonal coupling, noise ×0.5–2). The script prints the
modal frequencies, static gains and noise of the nominal plant and of
randomised ones, runs PID and SMC-NDO (paper gains, tuned for the nominal
model) on a spiral on each plant in one batched call
(``baselines.simulate_batch``: metrics only) and prints the true-pose RMSE
per axis; then it writes ``plants_error.png``, the θx error of SMC-NDO on the
nominal plant and on the first randomised one (``baselines.simulate``).

Run it::

    python examples/compare_plants.py --quick

``--quick``: 3 randomised plants and a 2 s spiral; default 20 plants
(the test plants' seeds 1000-1019) and the 30 s spiral.
"""

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from baselines import make_controller, simulate, simulate_batch
from ztt_env import StageParams
from ztt_env.references import make_reference

plt.switch_backend("agg")  # files only, no window

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="3 plants, 2 s spiral")
parser.add_argument("--out", default="results/examples", help="directory of the figure")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

seeds = range(1000, 1003) if args.quick else range(1000, 1020)
plants = {"nominal": StageParams()} | {f"seed {s}": StageParams().randomize(s) for s in seeds}
ref = make_reference("spiral", duration=2.0 if args.quick else None)

print(f"{'plant':9s}{'f [Hz]: Z, θx, θy':>24s}{'G0 [µm, µrad per effort unit]':>31s}"
      f"{'noise [nm]':>12s}")
for name, p in plants.items():
    f = np.array(p.omega) / (2 * np.pi)
    g = np.array(p.dc_gain) * 1e6
    print(f"{name:9s}" + "".join(f"{x:8.1f}" for x in f) + "".join(f"{x:10.3f}" for x in g)
          + f"{p.noise_std * 1e9:12.2f}")

# One compiled call per controller: every plant, noise seed 0.
print(f"\n{ref.name}, true-pose RMSE [um, urad, urad]")
for ctrl in ("pid", "smc_ndo"):
    batch = simulate_batch(ref, make_controller(ctrl), list(plants.values()), seeds=0,
                           n_runs=len(plants))
    rmse = batch.rmse_true * 1e6  # (n_runs, 3)
    for name, r in zip(plants, rmse, strict=True):
        print(f"{ctrl:8s} {name:9s} Z {r[0]:.4f}  θx {r[1]:.3f}  θy {r[2]:.3f}")

fig, ax = plt.subplots(figsize=(8, 3.5))
for name in list(plants)[:2]:
    res = simulate(ref, make_controller("smc_ndo"), plants[name], seed=0)
    ax.plot(res.t, res.error_true[:, 1] * 1e6, lw=0.7, label=name)
ax.set_xlabel("t [s]")
ax.set_ylabel("θx error [µrad]")
ax.set_title(f"SMC-NDO on the {ref.name}: nominal vs a randomised plant")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(out / "plants_error.png", dpi=110)
print(f"wrote {out / 'plants_error.png'}")
