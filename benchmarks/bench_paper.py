"""Wall time of ``ztt bench`` (the full paper benchmark, 5 noise seeds per cell), cold and warm.

Cold: a fresh, empty numba cache directory (``NUMBA_CACHE_DIR``), so every
kernel compiles; warm: the same directory again. Each run is a separate
``python -m ztt.cli bench`` process writing into a temporary directory, so
the import and figure time count too. Prints the times; asserts nothing.
Run: ``python benchmarks/bench_paper.py [--quick] [--no-figures]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def _run(args: list[str], cache: str, out: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ztt.cli", "bench", "--out", out, *args], env=env,
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    """Time ``ztt bench`` on an empty and then on a filled numba cache."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="time `ztt bench --quick`")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    ns = parser.parse_args()
    args = (["--quick"] if ns.quick else ["--seeds", "5"]) + (
        ["--no-figures"] if ns.no_figures else [])
    with tempfile.TemporaryDirectory() as tmp:
        cache, out = os.path.join(tmp, "numba"), os.path.join(tmp, "results")
        cold = _run(args, cache, out)
        warm = _run(args, cache, out)
    print(f"ztt bench {' '.join(args)}: cold (empty numba cache) {cold:.1f} s, "
          f"warm {warm:.1f} s")


if __name__ == "__main__":
    main()
