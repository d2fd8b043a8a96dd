"""Numba's on-disk kernel caches are never loaded by a process on another CPU.

Numba keys each cached kernel by its signature and by its code generator's "magic tuple":
the target triple, the CPU name and the CPU's feature string (``numba/core/caching.py``,
``_CacheImpl._index_key``; ``numba/core/codegen.py``, ``CPUCodegen.magic_tuple``).  A cache
written where the CPU has AVX-512 is therefore a miss where it has not: the kernel is compiled
anew for that CPU and its entry added beside the first.  A checkout copied between machines,
a shared home directory or a Docker image built elsewhere costs a compile (which the commands
do before any link opens: ``warm_up``), never a kernel built for another CPU.

Another CPU is stood in for by ``NUMBA_CPU_NAME``/``NUMBA_CPU_FEATURES`` in a child process
(the settings Numba documents for building caches for other machines), with the cache in a
folder of the test's own (``NUMBA_CACHE_DIR``) so that the checkout's caches are untouched.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# one small kernel of the plant: qmul's signature and bits are what every CPU must agree on
PROBE = """
import json
from numba.core import config
from dynamics.kernels import qmul
r = qmul(0.5, 0.5, 0.5, 0.5, 0.9, 0.1, -0.3, 0.2)
stats = qmul.stats
print(json.dumps({
    "hits": sum(stats.cache_hits.values()),
    "misses": sum(stats.cache_misses.values()),
    "cpu": config.CPU_NAME,
    "value": [float.hex(v) for v in r],
}))
"""

# a CPU other than this one as Numba sees it: the baseline x86-64 or AArch64 model, no extras
OTHER_CPU = {"NUMBA_CPU_NAME": "generic", "NUMBA_CPU_FEATURES": ""}


def _probe(cache_dir: Path, other_cpu: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CPU")}
    env["NUMBA_CACHE_DIR"] = str(cache_dir)
    env["PYTHONPATH"] = str(ROOT)
    if other_cpu:
        env.update(OTHER_CPU)
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, cwd=ROOT, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _index_entries(cache_dir: Path) -> list[tuple]:
    """The (triple, CPU name, features) of every entry in qmul's cache index."""
    import pickle

    (index,) = [p for p in cache_dir.rglob("*.nbi") if "qmul" in p.name]
    with index.open("rb") as f:
        pickle.load(f)  # Numba's version
        _stamp, overloads = pickle.loads(f.read())
    return [key[1] for key in overloads]


def test_a_cache_written_on_one_cpu_is_not_loaded_on_another(tmp_path):
    here = _probe(tmp_path, other_cpu=False)
    assert here["misses"] == 1 and here["hits"] == 0  # a new cache: compiled and written
    again = _probe(tmp_path, other_cpu=False)
    assert again["hits"] == 1 and again["misses"] == 0  # the same CPU loads it
    other = _probe(tmp_path, other_cpu=True)
    assert other["cpu"] == "generic"
    assert other["misses"] == 1 and other["hits"] == 0  # not this CPU's kernel: compiled anew
    entries = _index_entries(tmp_path)
    assert len(entries) == 2 and len({e[1:] for e in entries}) == 2, entries
    assert any(e[1] == "generic" and e[2] == "" for e in entries), entries
    # each CPU now finds its own entry, and both compute the same bits (no FMA is contracted:
    # the kernels are compiled without fastmath)
    assert _probe(tmp_path, other_cpu=True)["hits"] == 1
    assert _probe(tmp_path, other_cpu=False)["hits"] == 1
    assert other["value"] == here["value"]
