"""The keyed numba cache is scoped to this project's kernels.

Each case runs in a fresh interpreter: numba reads its configuration and picks
a function's cache locator once, at import and decoration time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from ztt_env import _numba_cache as nc

ROOT = Path(__file__).resolve().parents[1]

_PROBE = textwrap.dedent("""
    import json, os, sys
    sys.path.insert(0, sys.argv[1])
    import numba
    before = (os.environ.get("NUMBA_CACHE_DIR"), numba.config.CACHE_DIR)
    import ztt_env  # installs the locator
    from ztt_env.loop import kernels as K
    import other_mod  # an unrelated numba function with cache=True
    assert other_mod.twice(2.0) == 4.0  # compiles and writes its cache
    after = (os.environ.get("NUMBA_CACHE_DIR"), numba.config.CACHE_DIR)
    print(json.dumps({"before": before, "after": after,
                      "ours": K.use_phased._cache.cache_path,
                      "other": other_mod.twice._cache.cache_path,
                      "key_dir": str(ztt_env._numba_cache.cache_dir())}))
""")


def _run(tmp_path: Path, env_changes: dict[str, str | None]) -> dict:
    other = tmp_path / "other"
    other.mkdir()
    (other / "other_mod.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n")
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env["PYTHONPATH"] = str(ROOT)
    env.update({k: v for k, v in env_changes.items() if v is not None})
    out = subprocess.run([sys.executable, "-c", _PROBE, str(other)], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_source_hash_covers_every_module_of_both_packages(tmp_path: Path) -> None:
    """numba checks only a kernel's own file; an edit to a file it inlines must still miss
    the cache, so the key hashes every source of both packages."""
    for pkg in ("ztt_env", "baselines"):
        (tmp_path / pkg / "plant").mkdir(parents=True)
        (tmp_path / pkg / "plant" / "packing.py").write_text("I_A = 0\n")
    h0 = nc._source_hash(tmp_path)
    (tmp_path / "baselines" / "plant" / "packing.py").write_text("I_A = 1\n")
    assert nc._source_hash(tmp_path) != h0


def test_default_cache_leaves_numba_config_and_other_functions_alone(tmp_path: Path) -> None:
    res = _run(tmp_path, {"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    assert res["before"] == res["after"] == [None, ""]  # neither env nor numba config touched
    key_dir = Path(res["key_dir"])
    assert key_dir.parent == tmp_path / "xdg" / "ztt" / "numba"
    assert Path(res["ours"]).parent == key_dir  # our kernel: in the keyed directory
    # the unrelated function: numba's own default, the __pycache__ beside its file
    assert Path(res["other"]) == tmp_path / "other" / "__pycache__"
    assert any((tmp_path / "other" / "__pycache__").glob("other_mod.twice-*.nbi"))


def test_user_numba_cache_dir_is_kept_and_ours_is_keyed_inside(tmp_path: Path) -> None:
    user = tmp_path / "mine"
    res = _run(tmp_path, {"NUMBA_CACHE_DIR": str(user)})
    assert res["before"] == res["after"] == [str(user), str(user)]
    assert Path(res["ours"]).parent.parent == user / "ztt"  # keyed under the user's directory
    other = Path(res["other"])
    assert other.parent == user and "ztt" not in other.relative_to(user).parts
    assert any(other.glob("other_mod.twice-*.nbi"))


_LAW = textwrap.dedent('''
    from numba import njit
    from ztt_env.loop import ZERO3, Controller

    N_PARAMS, N_STATE = 1, 0

    @njit(cache=True)
    def step(p, s, q, qd, r, rd, rdd, sat, ref_pos, ri, kr):
        u = (-p[0] * (q[0] - r[0]), -p[0] * (q[1] - r[1]), -p[0] * (q[2] - r[2]))
        return u, u, ZERO3, s

    @njit(cache=True)
    def observe(p, s, q, qd, u):
        return s

    class Stiff(Controller):
        law, name = __name__, "stiff"

        def _fill(self, cp):
            cp[0] = 10.0
''')

_RUN_LAW = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, sys.argv[1])
    from cache_probe_law import Stiff
    from ztt_env.loop import simulate
    from ztt_env.loop.codegen import loop_module
    from ztt_env.references import make_reference
    simulate(make_reference("star", duration=0.01), Stiff(), seed=0)
    kern = loop_module(Stiff.law).closed_loop_serial
    print(json.dumps({"hits": sum(kern.stats.cache_hits.values()),
                      "misses": sum(kern.stats.cache_misses.values()),
                      "file": kern.py_func.__code__.co_filename}))
""")


def test_a_laws_loop_is_compiled_once_and_loaded_from_the_disk_cache(tmp_path: Path) -> None:
    """The loop built for a law of a user's module (ztt_env.loop.codegen) is cached on disk:
    a second process loads it, compiling nothing, from a file under the keyed cache."""
    (tmp_path / "cache_probe_law.py").write_text(_LAW)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    runs = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", _RUN_LAW, str(tmp_path)], env=env,
                             cwd=tmp_path, capture_output=True, text=True, timeout=600,
                             check=False)
        assert out.returncode == 0, out.stderr
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert runs[1]["hits"] >= 1 and runs[1]["misses"] == 0, runs
    assert Path(runs[1]["file"]).parent == nc.generated_dir(), runs
