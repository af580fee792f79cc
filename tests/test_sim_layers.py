"""The simulator's layer contract (pyproject.toml, checked by `lint-imports`) names every
module of `dexemg_cli.sim`: a module left out of it would escape the layering unseen."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "src" / "dexemg_cli" / "sim"


def sim_contract() -> dict:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    return next(c for c in config["contracts"]
                if c["type"] == "layers" and c.get("containers") == ["dexemg_cli.sim"])


def test_every_sim_module_has_a_layer() -> None:
    placed = [m for layer in sim_contract()["layers"] for m in re.split(r"[|:]", layer)]
    placed = [m.strip() for m in placed]
    modules = {p.stem for p in SIM.glob("*.py") if p.stem != "__init__"}
    assert len(placed) == len(set(placed)), "a module is placed twice"
    assert set(placed) == modules, (f"not placed: {sorted(modules - set(placed))}; "
                                    f"no such module: {sorted(set(placed) - modules)}")
