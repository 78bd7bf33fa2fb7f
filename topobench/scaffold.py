"""``topobench new-plugin NAME``: a ready plugin package from the shipped template.

The template (``topobench/plugin_template``) is a complete, installable
package: a pyproject declaring the ``topobench`` entry point, a module whose
``register_strategies`` hook registers one strategy with a pydantic options
model, a README and tests that include running ``topobench check``.  The
package installs and passes its tests unchanged; authors then replace the
strategy.
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path
from string import Template

from .errors import OptionError

NAME_RE = re.compile(r"^[a-z][a-z0-9]*(-[a-z0-9]+)*$")
_FILES = {
    "pyproject.toml.tmpl": "pyproject.toml",
    "README.md.tmpl": "README.md",
    "__init__.py.tmpl": "{module}/__init__.py",
    "test_plugin.py.tmpl": "tests/test_{module}.py",
}


def new_plugin(name: str, parent: Path) -> Path:
    """Write ``<parent>/topobench-<name>/``; refuses to overwrite anything."""
    if not NAME_RE.fullmatch(name):
        raise OptionError(f"plugin name {name!r}: use lower-case letters, digits and single hyphens, e.g. my-walk")
    module = "topobench_" + name.replace("-", "_")
    dist = f"topobench-{name}"
    root = parent / dist
    if root.exists():
        raise OptionError(f"{root} already exists; choose another name or directory")
    from .paths import check_output_dir

    check_output_dir(parent, "--dir")
    values = {"name": name, "module": module, "dist": dist}
    tmpl = resources.files(__package__).joinpath("plugin_template")
    for src, dst in _FILES.items():
        target = root / dst.format(module=module)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(Template(tmpl.joinpath(src).read_text()).substitute(values))
    return root
