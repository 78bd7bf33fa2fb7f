"""The plugin framework: hooks, loading from real installed packages, check, new-plugin."""

from __future__ import annotations

import gc
import inspect
import os
import sys
import textwrap
import types
import weakref
from pathlib import Path

import pytest

from topobench import hookspecs
from topobench.belief import Belief
from topobench.harness.trial import run_trial
from topobench.plugins import Entry, load_registry
from topobench.protocols import TrialSpec
from topobench.robot import Robot
from topobench.strategies.base import NoOptions
from topobench.worlds.world import World

from helpers import pip_install_target, plugin_package, run_cli, run_package_tests

HOOKS = {name for name, f in vars(hookspecs).items() if callable(f) and hasattr(f, "topobench_spec")}

# every hook, and the test plugin below that exercises it
HOOK_TESTS = {"register_strategies": "good", "register_managers": "good", "register_suites": "good"}


def test_every_hookspec_is_documented_and_tested():
    assert HOOKS == set(HOOK_TESTS)
    for name in HOOKS:
        f = getattr(hookspecs, name)
        assert list(inspect.signature(f).parameters) == ["register"], name
        doc = inspect.getdoc(f) or ""
        assert "register(name, " in doc and len(doc) > 100, name


GOOD = '''
from typing import Any
from pydantic import BaseModel, ConfigDict
from topobench.hookspecs import hookimpl
from topobench.mapping.managers import HMAOptions, make_manager
from topobench.suites import load_builtin_suite


class Opts(BaseModel):
    model_config = ConfigDict(extra="forbid")
    step: int = 1


class Stepper:
    def __init__(self, options):
        self.k = options.step

    def reset(self, seed):
        pass

    def act(self, observation, belief):
        return 0 if observation.degree == 1 else self.k % observation.degree or 1


@hookimpl
def register_strategies(register: Any) -> None:
    register("stepper", Stepper, options=Opts, description="test strategy")


@hookimpl
def register_managers(register: Any) -> None:
    register("tiny-hma", lambda o: make_manager("hma", HMAOptions(n=5)), description="hma with n=5")


@hookimpl
def register_suites(register: Any) -> None:
    register("tiny-copy", lambda: load_builtin_suite("ci-tiny"), description="the ci-tiny worlds again")
'''

BROKEN = {
    "importerror": "import no_such_module_anywhere\n",
    "raising": textwrap.dedent('''
        from topobench.hookspecs import hookimpl

        @hookimpl
        def register_strategies(register):
            raise RuntimeError("boom in the hook")
        '''),
    "misspelled": textwrap.dedent('''
        from topobench.hookspecs import hookimpl

        @hookimpl
        def register_stratgies(register):
            pass
        '''),
    "clash": textwrap.dedent('''
        from topobench.hookspecs import hookimpl
        from topobench.strategies import LBE

        @hookimpl
        def register_strategies(register):
            register("lbe", LBE, options=LBE.Options)
        '''),
}


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The test plugins, really installed (pip) into a directory put on PYTHONPATH."""
    root = tmp_path_factory.mktemp("plugins")
    pkgs = [plugin_package(root, "good", GOOD)] + [plugin_package(root, n, c) for n, c in BROKEN.items()]
    return pip_install_target(root / "site", *pkgs)


def _env(site: Path, allow: str | None) -> dict[str, str]:
    env = {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    if allow is not None:
        env["TOPOBENCH_PLUGINS"] = allow
    return env


def test_broken_plugins_are_reported_once_and_the_rest_load(site):
    r = run_cli("list", "--json", env=_env(site, "good,importerror,raising,misspelled"))
    assert r.code == 0, r.err
    doc = r.json()
    names = {(e["kind"], e["name"]): e for e in doc["entries"]}
    assert names[("strategy", "stepper")]["plugin"] == "good" and names[("strategy", "stepper")]["version"] == "1.2.3"
    assert ("manager", "tiny-hma") in names and ("suite", "tiny-copy") in names
    assert ("strategy", "lbe") in names and names[("strategy", "lbe")]["plugin"] == "topobench"
    failures = {f["plugin"]: f["reason"] for f in doc["failures"]}
    assert set(failures) == {"importerror", "raising", "misspelled"}
    assert "ModuleNotFoundError" in failures["importerror"] and "no_such_module_anywhere" in failures["importerror"]
    assert "boom in the hook" in failures["raising"]
    assert "register_stratgies" in failures["misspelled"]
    for p in ("importerror", "raising", "misspelled"):
        assert r.err.count(f"plugin {p!r} not loaded") == 1
    assert names[("strategy", "stepper")]["options"]["properties"]["step"]["default"] == 1


def test_a_plugin_strategy_runs_through_the_cli(site):
    r = run_cli("run", "--world", "tiny-copy:2", "--strategy", "stepper", "--strategy-option", "step=2",
                "--manager", "tiny-hma", "--stop", "steps:30", "--json", env=_env(site, "good"))
    assert r.code == 0, r.err
    assert r.json()["steps"] == 30 and r.json()["max_hypotheses"] <= 5


def test_allowlist(site):
    only = run_cli("list", "--json", env=_env(site, "good")).json()
    assert {f["plugin"] for f in only["failures"]} == set() and "good" in only["plugins"]
    none = run_cli("list", "--json", env=_env(site, "")).json()
    assert set(none["plugins"]) == {"topobench"}
    assert all(e["plugin"] == "topobench" for e in none["entries"])


def test_a_name_clash_is_an_error_naming_both_plugins(site):
    r = run_cli("list", env=_env(site, "clash"))
    assert r.code == 2
    assert "strategy 'lbe' is registered by both plugin 'topobench' and plugin 'clash'" in r.err


def test_the_example_plugin_is_installed_and_loads():
    reg = load_registry()
    e = reg.get("strategy", "random-walk")
    assert e.plugin == "randomwalk" and e.version == "0.1.0"


def test_new_plugin_package_installs_and_passes_its_tests(tmp_path):
    r = run_cli("new-plugin", "my-walk", "--dir", str(tmp_path))
    assert r.code == 0, r.err
    pkg = tmp_path / "topobench-my-walk"
    assert (pkg / "pyproject.toml").exists() and (pkg / "topobench_my_walk" / "__init__.py").exists()
    t = run_package_tests(pkg, tmp_path)
    assert t.returncode == 0, t.stdout + t.stderr
    assert "3 passed" in t.stdout
    again = run_cli("new-plugin", "my-walk", "--dir", str(tmp_path))
    assert again.code == 2 and "already exists" in again.err
    bad = run_cli("new-plugin", "My Walk", "--dir", str(tmp_path))
    assert bad.code == 2 and "lower-case" in bad.err


# --- check -----------------------------------------------------------------------

CHECKME = textwrap.dedent('''
    import numba
    import numpy as np
    from topobench.hookspecs import hookimpl


    class _Base:
        def __init__(self, options):
            self.rng = None

        def reset(self, seed):
            self.rng = np.random.default_rng(seed)


    class Nondeterministic(_Base):
        def act(self, observation, belief):
            import random

            return random.randrange(observation.degree)


    class Invalid(_Base):
        def act(self, observation, belief):
            return observation.degree


    class Raising(_Base):
        def act(self, observation, belief):
            if observation.degree == 3:
                raise ValueError("cannot handle degree 3")
            return 0


    @numba.njit
    def _spin(n):
        x = 0
        while n > 0:
            x += 1
        return x


    class Spinner(_Base):
        """Hangs in compiled code, where no Python signal handler ever runs."""

        def act(self, observation, belief):
            return _spin(1)


    @hookimpl
    def register_strategies(register):
        for cls in (Nondeterministic, Invalid, Raising, Spinner):
            register(cls.__name__.lower(), cls)
''')


def test_check_fails_broken_strategies_with_the_reason(tmp_path):
    """Real installed strategies, checked refereed and sandboxed: each fails the one
    check it breaks, with the reason; a numba spin loop is killed as a hang."""
    site = pip_install_target(tmp_path / "site", plugin_package(tmp_path, "checkme", CHECKME))
    r = run_cli("check", "checkme", "--json", env=_env(site, "checkme"))
    assert r.code == 1, r.err
    reports = {rep["entry"]: rep for rep in r.json()["reports"]}
    expect = {"nondeterministic": ("same seed", "differ from step"), "invalid": ("valid actions", "invalid action"),
              "raising": ("valid actions", "cannot handle degree 3"), "spinner": ("valid actions", "hangs at step 0")}
    assert set(reports) == set(expect)
    for name, (check, words) in expect.items():
        failed = [c for c in reports[name]["checks"] if not c["ok"]]
        assert len(failed) == 1 and failed[0]["name"].startswith(check) and words in failed[0]["detail"], name


@pytest.mark.parametrize("name", ["bft", "bfet", "lbe", "full", "dst", "hma"])
def test_check_passes_the_builtins(name):
    r = run_cli("check", name, "--json")
    assert r.code == 0, r.out + r.err
    assert r.json()["ok"]


def test_check_cli_exit_1_on_failure_and_unknown_name_is_2(site):
    r = run_cli("check", "nope")
    assert r.code == 2 and "nothing to check called 'nope'" in r.err


# --- the belief ------------------------------------------------------------------

_PROXIES = (weakref.ProxyType, weakref.CallableProxyType)


def _reaches(roots, banned_types) -> list[str]:
    """Objects reachable from ``roots`` through references, not crossing into modules,
    classes or functions' globals; returns the banned ones found."""
    module_dicts = {id(vars(m)) for m in list(sys.modules.values()) if m is not None}
    seen, stack, found = set(), list(roots), []
    while stack:
        o = stack.pop()
        if id(o) in seen:
            continue
        seen.add(id(o))
        if type(o) in _PROXIES:
            # A proxy forwards isinstance to its object, and raises once the object
            # is gone (numba's compiled code holds llvmlite's proxies, some dead).
            try:
                if isinstance(o, banned_types):
                    found.append(o.__class__.__name__)
            except ReferenceError:
                pass
            continue
        if isinstance(o, weakref.ReferenceType):
            stack.append(o())  # a weak reference still leads to its object while it lives
            continue
        if isinstance(o, banned_types):
            found.append(type(o).__name__)
            continue
        if isinstance(o, (types.ModuleType, type)) or id(o) in module_dicts:
            continue
        if isinstance(o, types.FunctionType):
            stack.extend(c.cell_contents for c in (o.__closure__ or ()) if _filled(c))
            stack.extend(o.__defaults__ or ())
            continue
        stack.extend(gc.get_referents(o))
    return found


def _filled(cell) -> bool:
    try:
        cell.cell_contents
        return True
    except ValueError:
        return False


class _Secret:
    """Stands for the world in the walk's own test."""


def test_the_walk_sees_through_weak_references_and_survives_dead_ones():
    """The walk below must find what a weak reference or a live proxy leads to, and a
    dead proxy (numba's compiled code holds some) must not stop it."""
    secret, gone = _Secret(), _Secret()
    dead = weakref.proxy(gone)
    del gone
    gc.collect()
    assert _reaches([[dead, weakref.ref(secret)]], _Secret) == ["_Secret"]
    assert _reaches([{"k": (dead, weakref.proxy(secret))}], _Secret) == ["_Secret"]
    assert _reaches([[dead]], _Secret) == []


class Snooper:
    """A strategy that keeps whatever it is handed, then reads the belief."""

    def __init__(self, options):
        self.seen = []

    def reset(self, seed):
        pass

    def act(self, observation, belief):
        self.seen.append((observation, belief))
        list(belief)
        return 0 if observation.degree == 1 else 1


def test_nothing_reachable_from_a_strategys_arguments_leads_to_the_world():
    from topobench.plugins import Registry

    reg = load_registry()
    snoop = Snooper(None)
    reg.entries["strategy"]["snooper"] = Entry("strategy", "snooper", lambda o: snoop, NoOptions, "", "t", "0")
    run_trial(TrialSpec(world="paper-10-1.2:0", strategy="snooper", stop="steps:40"), reg)
    assert len(snoop.seen) == 40
    found = _reaches([x for pair in snoop.seen for x in pair] + [y for _, b in snoop.seen for y in b],
                     (World, Robot, Registry))
    assert found == []


def test_the_belief_is_lazy():
    calls = []
    b = Belief(lambda k: calls.append(k) or [], lambda: 7)
    assert len(b) == 7 and calls == []
    reg = load_registry()

    class Counting:
        exports = 0

    import topobench.mapping.managers as mgrs

    orig = mgrs.TreeManager.ranked

    def spy(self, limit=None):
        Counting.exports += 1
        return orig(self, limit)

    mgrs.TreeManager.ranked = spy
    try:
        run_trial(TrialSpec(world="paper-10-1.2:0", strategy="lbe", stop="steps:50"), reg)
    finally:
        mgrs.TreeManager.ranked = orig
    assert Counting.exports == 1  # only the harness's final scoring
