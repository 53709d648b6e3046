"""Cache and sweep engine: atomic writes, resume after a real interrupted sweep, pool and Dask == serial."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from validation.cache import Cache, content_hash
from validation.pipeline import PackCase, PackCaseResult, pack_cases, run_packs
from validation.sweep import sweep

TINY = Path(__file__).with_name("tiny.toml")
KILL_WAIT = 300.0
"""Seconds to wait for the first case of the interrupted sweep to land (a tiny pack takes a few seconds,
plus numba compilation in the fresh process on a shared machine)."""


def _double(x):
    return {"x": x, "y": 2.0 * x}


def test_cache_round_trip_is_exact(tmp_path):
    c = Cache(tmp_path)
    value = {"bulk": 0.1 + 0.2, "stiffness": [[1.0 / 3.0]]}
    c.put("ab" * 32, value)
    assert c.get("ab" * 32) == value


def test_cache_leaves_no_temporary_files(tmp_path):
    c = Cache(tmp_path)
    for k in range(3):
        c.put(content_hash(k), {"k": k})
    files = [p.name for p in tmp_path.rglob("*") if p.is_file()]
    assert len(files) == 3 and all(f.endswith(".json") and not f.startswith(".") for f in files)


def test_content_hash_depends_on_content_not_order():
    assert content_hash({"a": 1, "b": 2.5}) == content_hash({"b": 2.5, "a": 1})
    assert content_hash({"a": 1}) != content_hash({"a": 1.0000001})


def test_pack_case_key_covers_every_input(tiny_scene):
    a, b = pack_cases(tiny_scene)[:2]
    assert a.key() != b.key()
    assert pack_cases(tiny_scene.with_preset(force_tol=1e-7))[0].key() != a.key()


def test_sweep_uses_the_cache(tmp_path):
    first = sweep([1, 2, 3], _double, key=content_hash, cache=tmp_path, workers=1, progress=False)
    again = sweep([1, 2, 3, 4], _double, key=content_hash, cache=tmp_path, workers=1, progress=False)
    assert (first.computed, again.computed, again.cached) == (3, 1, 3)
    assert again.results[:3] == first.results


@pytest.fixture(scope="module")
def lattice_serial(lattice_scene):
    return run_packs(lattice_scene, workers=1, cache=None, progress=False)


def test_serial_lattice_cases_are_ok(lattice_serial):
    assert [r.status for r in lattice_serial.results] == ["ok"] * len(lattice_serial.results)


def test_local_pool_equals_serial_exactly(lattice_scene, lattice_serial):
    pooled = run_packs(lattice_scene, workers=2, cache=None, progress=False)
    assert pooled.scheduler == "local-pool(2)"
    assert pooled.results == lattice_serial.results


def test_dask_local_cluster_equals_serial_exactly(lattice_scene, lattice_serial):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        out = run_packs(lattice_scene, scheduler=cluster.scheduler_address, cache=None, progress=False)
    assert out.scheduler.startswith("dask(")
    assert out.computed == len(lattice_serial.results)
    assert out.results == lattice_serial.results


def test_interrupted_sweep_resumes_without_recomputing(small_random_scene, tmp_path):
    total = len(small_random_scene.pack.all_pressures)
    scene_file = tmp_path / "scene.json"
    cache_dir = tmp_path / "cache"
    scene_file.write_text(json.dumps(small_random_scene.to_dict()))
    code = ("import json, sys; from validation.scenes import parse_scene; from validation.pipeline import run_packs; "
            "run_packs(parse_scene(json.load(open(sys.argv[1]))), cache=sys.argv[2], workers=1, progress=False)")
    cmd = [sys.executable, "-c", code, str(scene_file), str(cache_dir)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.monotonic()
    try:
        while len(Cache(cache_dir)) == 0 and time.monotonic() - t0 < KILL_WAIT and proc.poll() is None:
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    landed = len(Cache(cache_dir))
    assert 1 <= landed < total
    for f in cache_dir.rglob("*.json"):
        json.loads(f.read_text())  # every entry complete (atomic os.replace)
    resumed = run_packs(small_random_scene, cache=cache_dir, workers=1, progress=False)
    assert (resumed.cached, resumed.computed) == (landed, total - landed)
    fresh = run_packs(small_random_scene, cache=None, workers=1, progress=False)
    assert resumed.results == fresh.results


def test_cached_results_decode_to_equal_dataclasses(lattice_scene, lattice_serial, tmp_path):
    run_packs(lattice_scene, workers=1, cache=tmp_path, progress=False)
    again = run_packs(lattice_scene, workers=1, cache=tmp_path, progress=False)
    assert again.cached == len(again.results)
    assert all(isinstance(r, PackCaseResult) for r in again.results)
    assert again.results == lattice_serial.results
