"""How benchmark results name files: relative to the project when inside it, else by name, so
a results file never carries one machine's absolute paths."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def project_path(path: str | Path) -> str:
    """`path` relative to the project root when it lies inside it, else its file name."""
    resolved = Path(path).resolve()
    return str(resolved.relative_to(ROOT)) if resolved.is_relative_to(ROOT) else resolved.name
