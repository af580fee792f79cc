"""Source specs (`lsl:type=EMG`, `gforce:AA:BB…`, `replay:FILE.mcap`, `synthetic`) → sources."""

from __future__ import annotations

import importlib

from dexemg_cli.devices.base import Source, StreamKind
from dexemg_cli.errors import DexemgError

# scheme → "module:function"; each function takes (argument: str, kind: StreamKind, **options).
_SCHEMES: dict[str, str] = {
    "lsl": "dexemg_cli.devices.lsl:open_lsl",
    "gforce": "dexemg_cli.devices.gforce:open_gforce",
    "openvr": "dexemg_cli.devices.openvr:open_openvr",
    "synthetic": "dexemg_cli.devices.synthetic:open_synthetic",
    "replay": "dexemg_cli.devices.replay:open_replay",
}


def open_source(spec: str, kind: StreamKind, **options: object) -> Source:
    """Build the source a spec names; unknown schemes list the valid ones."""
    scheme, _, argument = spec.partition(":")
    target = _SCHEMES.get(scheme)
    if target is None:
        valid = ", ".join(sorted(_SCHEMES))
        raise DexemgError(f"unknown source {spec!r}; valid sources start with: {valid}")
    # Device modules import their optional drivers (pylsl, bleak, openvr) when a source
    # starts, and say then what is missing; loading the module itself cannot fail.
    module_name, _, function_name = target.partition(":")
    return getattr(importlib.import_module(module_name), function_name)(argument, kind, **options)
