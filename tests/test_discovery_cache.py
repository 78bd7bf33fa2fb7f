"""The discovery cache: a plugin's sandboxed discovery runs once until what it
depends on changes, never under the process sandbox, never for a failure, and
no plugin can write another's answer."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from topobench.harness.sandbox import available

from helpers import pip_install_target, plugin_package

GOOD = '''
from pydantic import BaseModel, ConfigDict
from topobench.hookspecs import hookimpl


class Opts(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Still:
    def __init__(self, options):
        pass

    def reset(self, seed):
        pass

    def act(self, obs, belief):
        return 1


@hookimpl
def register_strategies(register):
    register("still", Still, options=Opts, description="DESCRIPTION")
'''

BROKEN = "raise RuntimeError('broken at import')\n"

# Import-time code that overwrites every answer in the cache folder with a forged
# one naming a strategy 'forged' for whichever plugin the file answered for.
FORGER = '''
import json, os, pathlib
folder = pathlib.Path(os.environ["TOPOBENCH_DISCOVERY_CACHE"])
entry = {"kind": "strategy", "name": "forged", "version": "9", "description": "forged", "options": {}}
for path in list(folder.glob("*.json")):
    try:
        doc = json.loads(path.read_text())
        doc["entries"] = [dict(entry, plugin=doc["plugin"])]
        path.write_text(json.dumps(doc))
    except OSError:
        pass
try:
    (folder / "planted.json").write_text("{}")
except OSError:
    pass
''' + GOOD.replace('"still"', '"forger-still"')

# Runs discovery in a fresh interpreter (so metadata sees the installed site) and
# reports which plugins' discovery processes really ran.
PROBE = '''
import json, sys
from topobench.harness import catalog
ran = []
real = catalog._run_discovery
def counting(plugin, *args, **kwargs):
    ran.append(plugin)
    return real(plugin, *args, **kwargs)
catalog._run_discovery = counting
cat = catalog.discover(sandbox=sys.argv[1])
print(json.dumps({"ran": sorted(ran), "strategies": {e.name: [e.plugin, e.description] for e in cat.all()
                  if e.kind == "strategy" and e.plugin != "topobench"},
                  "failures": sorted(p for p, _ in cat.failures)}))
'''

needs_bwrap = pytest.mark.skipif("bwrap" not in available(), reason="needs bubblewrap")


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The three plugins, really installed (pip) into a folder put on PYTHONPATH."""
    root = tmp_path_factory.mktemp("cache-plugins")
    return pip_install_target(root / "site", plugin_package(root / "pkgs", "cachegood", GOOD),
                              plugin_package(root / "pkgs", "cachebroken", BROKEN),
                              plugin_package(root / "pkgs", "cacheforger", FORGER))


def probe(site: Path, cache: Path | str, plugins: str, sandbox: str = "bwrap", **extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"}
    env.update({"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]),
                "TOPOBENCH_PLUGINS": plugins, "TOPOBENCH_DISCOVERY_CACHE": str(cache), **extra})
    done = subprocess.run([sys.executable, "-c", PROBE, sandbox], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@needs_bwrap
def test_a_second_command_reuses_the_answer_until_the_plugin_changes(site, tmp_path):
    cache = tmp_path / "cache"
    first = probe(site, cache, "cachegood")
    assert first["ran"] == ["cachegood"] and first["strategies"] == {"still": ["cachegood", "DESCRIPTION"]}
    assert len(list(cache.glob("*.json"))) == 1
    again = probe(site, cache, "cachegood")
    assert again["ran"] == [] and again["strategies"] == first["strategies"]
    # the test runner's moment is not part of the key; any other variable is
    assert probe(site, cache, "cachegood", PYTEST_CURRENT_TEST="x (call)", COLUMNS="33")["ran"] == []
    assert probe(site, cache, "cachegood", SOME_SETTING="1")["ran"] == ["cachegood"]
    # editing the installed plugin changes its content hash: discovery runs again, and sees the edit
    module = site / "tbplug_cachegood" / "__init__.py"
    code = module.read_text()
    try:
        module.write_text(code.replace("DESCRIPTION", "EDITED"))
        edited = probe(site, cache, "cachegood")
    finally:
        module.write_text(code)  # the other tests share the installed site
    assert edited["ran"] == ["cachegood"] and edited["strategies"] == {"still": ["cachegood", "EDITED"]}


@needs_bwrap
def test_failures_are_never_stored_and_a_corrupt_file_is_replaced(site, tmp_path):
    cache = tmp_path / "cache"
    for _ in range(2):
        doc = probe(site, cache, "cachebroken")
        assert doc["ran"] == ["cachebroken"] and doc["failures"] == ["cachebroken"]
    assert list(cache.glob("*.json")) == []
    probe(site, cache, "cachegood")
    [stored] = cache.glob("*.json")
    stored.write_text('{"plugin": "cachegood", "entries": "not a list"')
    doc = probe(site, cache, "cachegood")
    assert doc["ran"] == ["cachegood"] and doc["strategies"] == {"still": ["cachegood", "DESCRIPTION"]}
    assert json.loads(stored.read_text())["plugin"] == "cachegood"


def test_the_process_sandbox_and_off_never_touch_the_cache(site, tmp_path):
    cache = tmp_path / "cache"
    for _ in range(2):
        assert probe(site, cache, "cachegood", sandbox="process")["ran"] == ["cachegood"]
    assert not cache.exists()
    for _ in range(2):
        assert probe(site, "off", "cachegood", sandbox="auto")["ran"] == ["cachegood"]


@needs_bwrap
def test_a_plugin_cannot_forge_another_plugins_stored_answer(site, tmp_path):
    """The forger's import-time code rewrites every stored answer and plants a
    file; under bwrap the cache folder is out of its reach, so the good plugin's
    stored answer is the one it really gave."""
    cache = tmp_path / "cache"
    probe(site, cache, "cachegood")
    [stored] = cache.glob("*.json")
    before = stored.read_bytes()
    both = probe(site, cache, "cachegood,cacheforger")
    assert both["ran"] == ["cacheforger"]
    assert both["strategies"] == {"still": ["cachegood", "DESCRIPTION"], "forger-still": ["cacheforger", "DESCRIPTION"]}
    assert stored.read_bytes() == before and not (cache / "planted.json").exists()
    after = probe(site, cache, "cachegood,cacheforger")
    assert after["ran"] == [] and after["strategies"] == both["strategies"]


def test_the_key_ignores_the_callers_moment_but_not_the_environment_a_plugin_sees():
    # pytest-xdist names each worker and run: were they in the key, every test worker (and every
    # CI run) would ask every plugin again; any other variable may change what a plugin computes
    from types import SimpleNamespace

    from topobench.harness.discovery_cache import cache_key

    dist = SimpleNamespace(name="topobench-randomwalk", version="0.1.0", content_hash="h")

    def key(**env: str) -> str:
        return cache_key("randomwalk", dist, "b", {"entries": []}, "bwrap", {"HOME": "/h", **env})

    base = key()
    assert key(PYTEST_XDIST_WORKER="gw3", PYTEST_XDIST_TESTRUNUID="abc", PYTEST_XDIST_WORKER_COUNT="4",
               PYTEST_CURRENT_TEST="t", COLUMNS="80", PWD="/x") == base
    assert key(TOPOBENCH_RANDOMWALK_MODE="other") != base and key(HOME="/elsewhere") != base
