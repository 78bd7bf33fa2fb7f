"""Shared test helpers: running the CLI as a real subprocess, tiny worlds."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from topobench.worlds.world import build_world

ROOT = Path(__file__).resolve().parents[1]


class CLIResult:
    def __init__(self, proc: subprocess.CompletedProcess[str]) -> None:
        self.code = proc.returncode
        self.out = proc.stdout
        self.err = proc.stderr

    def json(self) -> Any:
        return json.loads(self.out)


def run_cli(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None, timeout: float = 300) -> CLIResult:
    full_env = {**os.environ, "COLUMNS": "200", **(env or {})}
    proc = subprocess.run([sys.executable, "-m", "topobench", *args], capture_output=True, text=True,
                          env=full_env, cwd=cwd, timeout=timeout)
    return CLIResult(proc)


def cycle_world(n: int):
    """A cycle; port 0 of vertex v leads to v+1, port 1 to v-1."""
    return build_world(f"cycle{n}", [[(v + 1) % n, (v - 1) % n] for v in range(n)])


def triangle_with_tail():
    """Vertices 0,1,2 a triangle; vertex 3 hangs off vertex 0."""
    return build_world("tri-tail", [[1, 2, 3], [2, 0], [0, 1], [0]])


def walk(world, strategy, seed: int = 0, max_steps: int = 20000, until_cover: bool = True):
    """Drive ``strategy`` on ``world`` without a manager; returns (robot, actions)."""
    from topobench.belief import EMPTY_BELIEF
    from topobench.robot import Robot

    import numpy as np

    robot = Robot(world, 0, feature_rng=np.random.default_rng(0))
    strategy.reset(seed)
    obs = robot.observe()
    actions = []
    while robot.steps < max_steps and not (until_cover and robot.covered):
        a = strategy.act(obs, EMPTY_BELIEF)
        actions.append(a)
        obs = robot.move(a)
    return robot, actions


def plugin_package(root: Path, name: str, code: str, version: str = "1.2.3") -> Path:
    """Write a one-module plugin package whose entry point ``name`` loads ``code``."""
    import textwrap

    pkg = root / f"src-{name}"
    mod = f"tbplug_{name}"
    (pkg / mod).mkdir(parents=True)
    (pkg / mod / "__init__.py").write_text(code)
    (pkg / "pyproject.toml").write_text(textwrap.dedent(f'''
        [build-system]
        requires = ["setuptools>=68"]
        build-backend = "setuptools.build_meta"
        [project]
        name = "tbplug-{name}"
        version = "{version}"
        [project.entry-points.topobench]
        {name} = "{mod}"
        [tool.setuptools]
        packages = ["{mod}"]
        '''))
    return pkg


def pip_install_target(target: Path, *packages: Path) -> Path:
    """Really install ``packages`` with pip into ``target`` (put it on PYTHONPATH to use them)."""
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(target), *map(str, packages)], check=True, capture_output=True, text=True)
    return target


def run_package_tests(pkg: Path, work: Path) -> subprocess.CompletedProcess[str]:
    """Install the plugin package ``pkg`` (into ``work/site``) and run its own tests against it."""
    target = pip_install_target(work / "site", pkg)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(pkg / "tests")],
                          capture_output=True, text=True, env=env, cwd=work)
