#!/usr/bin/env python3
"""Put the generated tables into README.md, so that no table there is retyped.

Every block of README.md between a line ``<!-- table: docs/NAME.md -->`` and the next
``<!-- /table -->`` is replaced by the Markdown table in that file (its lines from the
first that starts with ``|``). Run by scripts/docs_figures.sh after the experiments.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- table: (?P<path>[^ ]+) -->\n)(?P<body>.*?)(<!-- /table -->)",
                   re.DOTALL)


def table_of(path: Path) -> str:
    lines = path.read_text().splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("|")), None)
    if start is None:
        raise ValueError(f"{path}: no Markdown table in it")
    return "\n".join(line for line in lines[start:] if line.startswith("|")) + "\n"


def fill(readme: str, root: Path) -> str:
    return BLOCK.sub(lambda m: m.group(1) + table_of(root / m.group("path")) + m.group(4),
                     readme)


def main(argv: list[str]) -> int:
    if argv:  # it takes none: any (--help, a typo) must not rewrite README.md
        print(f"usage: readme_tables.py (no arguments; fills README.md's tables from docs/), "
              f"got {' '.join(argv)!r}", file=sys.stderr)
        return 2
    readme = ROOT / "README.md"
    try:
        text = fill(readme.read_text(), ROOT)
    except (OSError, ValueError) as err:
        print(f"readme_tables: error: {err}", file=sys.stderr)
        return 2
    readme.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
