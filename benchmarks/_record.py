"""Append a benchmark's table to BENCHMARKS.md with the command, the date and the machine."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import sys
from pathlib import Path

__all__ = ["machine", "markdown_table", "record"]

BENCHMARKS_MD = Path(__file__).resolve().parent.parent / "BENCHMARKS.md"


def machine() -> str:
    """Cores, CPU model and Python version of this machine."""
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {model}, Python {platform.python_version()}"


def markdown_table(header: list[str], rows: list[list[object]]) -> str:
    """A GitHub markdown table; floats with 4 significant digits."""

    def fmt(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(out)


def record(title: str, body: str, *, command: str | None = None, notes: str = "") -> None:
    """Print `body` and append it to BENCHMARKS.md under a dated heading."""
    command = command or "python -m benchmarks " + " ".join(sys.argv[1:])
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    text = (
        f"\n## {title}\n\n`{command}` — {stamp}, {machine()}\n\n{body}\n"
        + (f"\n{notes}\n" if notes else "")
    )
    print(text)
    with open(BENCHMARKS_MD, "a", encoding="utf-8") as fh:
        fh.write(text)
