"""Shared fixtures for mesh hands: wave22 exported as a vendor-style mesh package, imported."""

from __future__ import annotations

from pathlib import Path

import pytest

from dexemg_cli.hands import wave22
from dexemg_cli.hands.acm import MeshJudge
from dexemg_cli.hands.imported import import_hand
from dexemg_cli.hands.tessellate import write_mesh_package

__all__ = ["MeshJudge", "mesh_hand", "mesh_urdf"]


@pytest.fixture(scope="session")
def mesh_urdf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`ROOT/wave22_description/urdf/wave22_right.urdf` with one STL per link."""
    return write_mesh_package(wave22.spec("right"), tmp_path_factory.mktemp("vendor"))


@pytest.fixture(scope="session")
def mesh_hand(mesh_urdf: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The mesh package imported with default settings (auto proxies, sampled SRDF)."""
    out = tmp_path_factory.mktemp("hands") / "wave22_mesh"
    import_hand(mesh_urdf, out, samples=500)
    return out
