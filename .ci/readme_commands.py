"""The README's Quickstart commands, read from README.md so CI and the README never drift.

The Quickstart section holds exactly two fenced one-line commands: the main
command (set up and run the standard competition) and the test command (set
up and run the tests).  ``.ci/run`` runs both as written; the fresh-install
test runs the test command's install part (everything before its pytest step).

    python3 .ci/readme_commands.py main|test|install   # prints that command
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
SECTION = "## Quickstart"


def quickstart(text: str) -> dict[str, str]:
    """``{"main": ..., "test": ...}`` from the README's Quickstart section."""
    start = text.index(SECTION)
    end = text.find("\n## ", start + len(SECTION))
    section = text[start: end if end >= 0 else len(text)]
    blocks = [b.strip() for b in re.findall(r"^```[^\n]*\n(.*?)^```", section, flags=re.M | re.S)]
    if len(blocks) != 2 or any("\n" in b for b in blocks):
        raise ValueError(f"README's Quickstart must hold exactly two one-line commands, found {blocks!r}")
    main, test = blocks
    if "pytest" not in test or "pytest" in main:
        raise ValueError("README's Quickstart: the first command runs the competition, the second the tests")
    return {"main": main, "test": test}


def install_part(command: str) -> str:
    """The steps of ``command`` before its first ``python -m pytest`` step."""
    steps = command.split(" && ")
    cut = next(i for i, s in enumerate(steps) if s.startswith("python -m pytest"))
    return " && ".join(steps[:cut])


def main(argv: list[str]) -> int:
    if len(argv) != 1 or argv[0] not in ("main", "test", "install"):
        print("usage: readme_commands.py main|test|install", file=sys.stderr)
        return 2
    cmds = quickstart(README.read_text())
    print(install_part(cmds["test"]) if argv[0] == "install" else cmds[argv[0]])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
