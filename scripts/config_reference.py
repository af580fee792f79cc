"""Write docs/configuration.md: every key of every TOML file, its type, allowed range and default.

The reference is generated from the config dataclasses themselves (the same annotations the
loader validates against), so it cannot drift from the code:

    .venv/bin/python scripts/config_reference.py           # rewrite docs/configuration.md
    .venv/bin/python scripts/config_reference.py --check   # exit 1 if it is out of date
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing
from pathlib import Path
from typing import Any

from dexemg_cli.devices.recorder import CueFile
from dexemg_cli.retarget.config import RetargetFile
from dexemg_cli.synth.config import SynthConfig
from dexemg_cli.teleop.config import TeleopConfig
from dexemg_cli.toml_config import _split, _toml, describe
from dexemg_cli.train.config import TrainConfig

OUT = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"

FILES = (
    ("Retarget config", "`dexemg retarget --config FILE` (or a shipped name)", RetargetFile,
     "retargeting.md"),
    ("Training config (`train.toml`)", "`dexemg train --config FILE`", TrainConfig, "model.md"),
    ("Teleop config", "`dexemg teleop --config FILE`", TeleopConfig, "teleop.md"),
    ("Recording cues (`protocol.toml`)", "`dexemg record --cues FILE`", CueFile, "recording.md"),
    ("Synthetic session", "`load_synth_config(FILE)`: top-level keys or one `[synthetic]` "
     "table", SynthConfig, "synthetic.md"),
)

HEAD = """# Configuration files

Every configuration file is TOML, read by one typed loader: each key has a type and an allowed
range, and a file that breaks either is refused before anything runs, with one line naming the
file, the key, the expected type and the range (`dexemg` exits 2). There is no coercion: `"no"`
is not a boolean, `2.5` and `2.0` are not integers (write `2`), a scalar is not a table, and
a key the table does not have is an error (the message lists the valid ones). An integer is
accepted where a number is expected. Values given on the command line (`--rate`, `--epochs`…)
pass the same checks. Omitted keys keep their defaults.

Ranges: `[a, b]` includes both ends, `(a, b]` excludes a. Rules between keys (a rate ratio that
must be whole, a chain pair of equal length) are checked after the types and named in the
message. This page is generated from the code by `scripts/config_reference.py`.
"""


def _default(f: dataclasses.Field) -> str:
    if "doc_default" in f.metadata:
        return f.metadata["doc_default"]
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "required"
    if value is None:
        return "automatic"
    if isinstance(value, dict):
        return "{}"
    if isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
        return f"{len(value)} tables"
    return f"`{_toml(value)}`"


def _table_kind(annotation: Any) -> tuple[str, type] | None:
    """("table" | "array", dataclass) for a field that is a TOML table or array of tables."""
    tp, _ = _split(annotation)
    if dataclasses.is_dataclass(tp):
        return "table", tp
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis and dataclasses.is_dataclass(args[0]):
            return "array", args[0]
    return None


def _section(cls: type, name: str, array: bool, extra: list[str]) -> list[str]:
    hints = typing.get_type_hints(cls, include_extras=True)
    rows, nested = list(extra), []
    for f in dataclasses.fields(cls):
        kind = _table_kind(hints[f.name])
        if kind is not None:
            nested.append((f.name, kind))
            continue
        expected = f.metadata.get("doc_expected") or describe(hints[f.name])
        rows.append(f"| `{f.name}` | {expected} | {_default(f)} |")
    out = []
    if rows:
        title = f"[[{name}]]" if array else (f"[{name}]" if name else "top level")
        out += [f"`{title}`" if name else "Top level", "", "| key | expected | default |",
                "|---|---|---|", *rows, ""]
    for key, (kind, sub) in nested:
        full = f"{name}.{key}" if name else key
        more = ['| `preset` | one of "default", "emg2pose" (the starting point; other keys '
                'replace its values) | `"default"` |'] if full == "model" else []
        out += _section(sub, full, kind == "array", more)
    return out


def render() -> str:
    lines = [HEAD]
    for title, how, root, doc in FILES:
        lines += [f"## {title}", "", f"Read by {how}; what the keys mean: [{doc}]({doc}).", ""]
        lines += _section(root, "", False, [])
    return "\n".join(lines).rstrip() + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the file is out of date")
    args = ap.parse_args()
    text = render()
    if args.check:
        if not OUT.is_file() or OUT.read_text() != text:
            print(f"{OUT} is out of date; run scripts/config_reference.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
