"""Run one benchmark: ``python -m benchmarks NAME [options]`` (``python -m benchmarks`` lists them).

Each benchmark is a module ``benchmarks/bench_NAME.py`` with ``main(argv: list[str]) -> None``
that prints its table and appends it to BENCHMARKS.md through :func:`benchmarks._record.record`.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path


def _names() -> list[str]:
    here = Path(__file__).resolve().parent
    mods = pkgutil.iter_modules([str(here)])
    return sorted(m.name[6:] for m in mods if m.name.startswith("bench_"))


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: python -m benchmarks NAME [options]\nbenchmarks: " + ", ".join(_names()))
        return 0
    name = argv[0]
    if name not in _names():
        print(f"unknown benchmark {name!r}; have: {', '.join(_names())}", file=sys.stderr)
        return 2
    importlib.import_module(f"benchmarks.bench_{name}").main(argv[1:])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
