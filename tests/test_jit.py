"""The engine's kernels are compiled at import, once per installation, and said so once."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from numba.core.caching import UserProvidedCacheLocator

from topobench.harness.trial import run_trial
from topobench.mapping import fast
from topobench.mapping.jit import MESSAGE
from topobench.protocols import TrialSpec

from helpers import run_cli

TINY = {"name": "tiny", "version": "1", "description": "for tests", "seed": 3, "time_limit_s": 120, "memory_mb": 1024,
        "tracks": [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 2}], "manager": "hma",
                    "manager_options": {"n": 10}, "stop": "cover:2000"}]}


@pytest.mark.parametrize("manager, options, features, stop", [
    ("hma", {"n": 20}, None, "steps:40"),
    ("hma", {"n": 20, "use_features": True}, {"sigma": 4.0, "m": 3}, "steps:40"),
    ("hma", {"n": 20, "multigraph": True, "w1": 2.0}, None, "steps:40"),
    ("dst", {"gamma": 1.2, "c": 3}, None, "steps:40"),
    ("full", {"cap": 5000}, None, "steps:12"),
])
def test_trials_find_every_kernel_compiled(manager, options, features, stop):
    """A trial that compiled a new specialisation would time the compile as inference."""
    before = [list(k.signatures) for k in fast.ENTRY_KERNELS]
    assert all(before)  # compiled (or loaded) when the engine was imported
    for world in ("ci-tiny:0", "ci-tiny:3"):
        out = run_trial(TrialSpec(world=world, strategy="lbe", manager=manager, manager_options=options,
                                  features=features, stop=stop))
        assert out.result.status in ("ok", "exhausted"), out.result.reason
    assert [list(k.signatures) for k in fast.ENTRY_KERNELS] == before


def _cache_missing_one_kernel(folder: Path, missing: str) -> Path:
    """A ``NUMBA_CACHE_DIR`` holding this checkout's compiled kernels but ``missing``'s: the
    same path to ``cached()`` as a cold cache (any entry kernel absent), for a few seconds of
    compile instead of the whole minute (a fully cold compile is what the README's first
    command does on a fresh clone, and ``.ci/run`` runs it)."""
    # (importing the engine has filled the in-tree cache: loaded, or compiled there)
    src = Path(fast.__file__).parent / "__pycache__"
    dest = folder / UserProvidedCacheLocator.get_suitable_cache_subpath(fast.__file__)
    dest.mkdir(parents=True)
    for f in src.glob("*.nb[ic]"):
        if not f.name.startswith(f"fast.{missing}-"):
            shutil.copy2(f, dest / f.name)
    return dest


def test_a_cache_without_a_kernel_compiles_it_once_and_says_so_once(tmp_path):
    cache = tmp_path / "numba-cache"
    env = {"NUMBA_CACHE_DIR": str(cache), "TOPOBENCH_PLUGINS": "randomwalk"}
    folder = _cache_missing_one_kernel(cache, "_block_shapes")
    kept = {f.name: f.stat().st_mtime_ns for f in folder.iterdir()}
    comp = tmp_path / "tiny.json"
    comp.write_text(json.dumps(TINY))
    first = run_cli("compete", str(comp), "--entry", "lbe", "--only", "--workers", "2", "--results", str(tmp_path / "r.jsonl"),
                    "--out", str(tmp_path / "board"), env=env)
    assert first.code == 0, first.err
    assert first.err.count(MESSAGE) == 1  # the parent compiles; the trial server and trials find the cache
    assert MESSAGE not in first.out
    now = {f.name: f.stat().st_mtime_ns for f in folder.iterdir()}
    assert any(n.startswith("fast._block_shapes-") and n.endswith(".nbi") for n in now)  # compiled and cached
    assert {n: now[n] for n in kept} == kept  # the kernels it had were loaded, not compiled again
    again = run_cli("run", "--world", "ci-tiny:1", "--json", env=env)
    assert again.code == 0 and MESSAGE not in again.err
