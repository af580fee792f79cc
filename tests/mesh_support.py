"""Shared fixtures for mesh hands: wave22 exported as a vendor-style mesh package, imported."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from dexemg_cli.hands import wave22
from dexemg_cli.hands.acm import checked_geometry
from dexemg_cli.hands.imported import import_hand
from dexemg_cli.hands.robot import Robot, load_mesh_geometry
from dexemg_cli.hands.tessellate import write_mesh_package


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


class MeshJudge:
    """pinocchio's own computeCollisions on the URDF's original meshes, minus allowed pairs."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.geom = checked_geometry(load_mesh_geometry(robot), robot.model, robot.allowed_pairs)
        self.gdata = pin.GeometryData(self.geom)
        self.data = robot.model.createData()

    def colliding_pairs(self, q_rad: np.ndarray) -> list[tuple[str, str]]:
        pin.computeCollisions(self.robot.model, self.data, self.geom, self.gdata,
                              self.robot.to_pin(np.asarray(q_rad, float)), False)
        out = []
        for k, res in enumerate(self.gdata.collisionResults):
            if res.isCollision():
                cp = self.geom.collisionPairs[k]
                out.append((self.robot.model.frames[self.geom.geometryObjects[cp.first]
                                                    .parentFrame].name,
                            self.robot.model.frames[self.geom.geometryObjects[cp.second]
                                                    .parentFrame].name))
        return out

    def __call__(self, q_rad: np.ndarray) -> bool:
        return bool(self.colliding_pairs(q_rad))
