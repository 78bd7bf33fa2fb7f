"""A new user's first steps: the README's commands as written, in a new venv."""

from __future__ import annotations

import ensurepip
import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from helpers import ROOT


def _readme_commands():
    spec = importlib.util.spec_from_file_location("readme_commands", ROOT / ".ci" / "readme_commands.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def _copy_of_repository(dest: Path) -> Path:
    """The files a commit of this working tree would hold (what a fresh clone gets)."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout.split("\0")
    for name in filter(None, listed):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            (dest / name).write_bytes(src.read_bytes())
    return dest


def test_quickstart_has_the_main_and_the_test_command():
    rc = _readme_commands()
    cmds = rc.quickstart((ROOT / "README.md").read_text())
    assert cmds["main"].endswith("&& topobench compete standard")
    assert cmds["test"].startswith("python -m venv .venv && . .venv/bin/activate && ")
    assert rc.install_part(cmds["test"]) == cmds["test"][: cmds["test"].index(" && python -m pytest")]
    with pytest.raises(ValueError, match="exactly two"):
        rc.quickstart("## Quickstart\n\n```\na\n```\n\n## Next\n\n```\nb\n```\n")


def test_ci_runs_the_readme_commands_and_installs_nothing_of_its_own():
    ci = (ROOT / ".ci" / "run").read_text()
    assert "readme_commands.py main" in ci and "readme_commands.py test" in ci
    assert not re.findall(r"\bpip\b(?! and setuptools)", ci)  # no pip step besides the README's
    assert 'if [ "$rc" -eq 5 ]' in ci


def test_every_extra_a_message_names_exists():
    """A message or document telling users to ``pip install 'topobench[X]'`` names a real extra."""
    extras = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"])
    assert "rerun" not in extras  # recording is a core feature: rerun-sdk is a dependency
    files = [*ROOT.glob("topobench/**/*.py"), *ROOT.glob("topobench/**/*.tmpl"), *ROOT.glob("*.md"),
             *ROOT.glob("plugins/*/README.md")]
    named = {(f.name, m) for f in files for m in re.findall(r"topobench\[([a-z,]+)\]", f.read_text())}
    assert named and all(set(m.split(",")) <= extras for _, m in named), named


def _made_by_the_readme() -> bool:
    """Whether this interpreter's venv is the one ``.ci/run`` has just made with the README's
    test command (it names it in ``TOPOBENCH_README_VENV``; nothing else is installed there)."""
    made = os.environ.get("TOPOBENCH_README_VENV")
    return bool(made) and Path(made).resolve() == Path(sys.prefix).resolve()


@pytest.mark.slow  # a new venv and every dependency installed into it (~1-2 min with a warm pip cache)
def test_the_readme_install_works_in_a_new_venv_with_its_bundled_pip(tmp_path):
    """The README's install, then what it must have given.  Under ``.ci/run`` the venv this
    suite runs in is that install, just made from the checkout, so it is the one probed
    (a second install of every dependency would double CI's longest step); elsewhere a
    copy of the working tree is installed into a new venv, as a new user would."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    if _made_by_the_readme():
        copy, python = ROOT, Path(sys.executable)
    else:
        copy = _copy_of_repository(tmp_path / "clone")
        install = _readme_commands().install_part(_readme_commands().quickstart((copy / "README.md").read_text())["test"])
        env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
        proc = subprocess.run(["bash", "-c", f"set -euo pipefail; {install}"], cwd=copy, env=env, capture_output=True,
                              text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr[-3000:]
        python = copy / ".venv" / "bin" / "python"
    probe = """
import importlib.metadata as md, json
import pip, rerun, topobench, topobench_infogain, topobench_randomwalk, topobench_tabular
print(json.dumps({"pip": pip.__version__, "topobench": topobench.__file__,
                  "plugins": sorted(ep.name for ep in md.entry_points(group="topobench"))}))
"""
    seen = subprocess.run([str(python), "-c", probe], cwd=tmp_path, env=env,
                          capture_output=True, text=True, check=True)
    doc = json.loads(seen.stdout)
    assert doc["pip"] == ensurepip.version()  # nothing upgraded pip: the venv's own one did the install
    assert Path(doc["topobench"]).is_relative_to(copy)
    assert {"randomwalk", "infogain", "tabular"} <= set(doc["plugins"])
