"""The shipped agent on one cell family of the test protocol, warm, per speed.

Runs the shipped agent (``agents/data/default``) on star, logo and spiral at
each test speed, on the nominal plant with noise seeds 0-4 and on the 20
test plants (75 runs per speed, metrics only,
:func:`agents.rollout.simulate_agent_batch`), after one warm-up run, and
prints the wall time per speed beside the base alone on the same runs (the
ratio is the agent's cost; both run in the compiled loop). ``ztt
scoreboard`` runs each of these cells a second time without sensor noise.
Run: ``python benchmarks/bench_agent_family.py`` (about half a minute on
one core). Asserts nothing.
"""

from __future__ import annotations

import time

from agents import rollout
from agents.store import default_agent_path, load_agent
from baselines import simulate_batch
from ztt_env.calibration import calibrated_reference
from ztt_env.params import StageParams
from ztt_env.protocol import TEST_NOISE_SEEDS, TEST_REFERENCES, TEST_SPEEDS, test_plants


def main() -> None:
    """Time the agent and its base on each speed's cell family; print a table."""
    agent = load_agent(default_agent_path())
    plants = [StageParams()] * len(TEST_NOISE_SEEDS) + list(test_plants())
    seeds = list(TEST_NOISE_SEEDS) + [0] * (len(plants) - len(TEST_NOISE_SEEDS))
    base = agent.controller(plants[0].dt)
    print(f"the shipped agent ({agent.name}), {len(plants)} runs per shape, 3 shapes per speed")
    print(f"{'speed':>6s} {'agent (s)':>10s} {'base (s)':>9s} {'ratio':>6s}")
    for speed in TEST_SPEEDS:
        refs = [calibrated_reference(name, speed=speed) for name in TEST_REFERENCES]
        rollout.simulate_agent_batch(agent, refs[0], plants[:1], seeds[:1])  # warm
        t0 = time.perf_counter()
        for r in refs:
            rollout.simulate_agent_batch(agent, r, plants, seeds)
        ta = time.perf_counter() - t0
        t0 = time.perf_counter()
        for r in refs:
            simulate_batch(r, base.base, plants, seeds=seeds)
        tb = time.perf_counter() - t0
        print(f"{'x' + format(speed, 'g'):>6s} {ta:10.1f} {tb:9.1f} {ta / tb:6.2f}")


if __name__ == "__main__":
    main()
