"""PyBullet, headless: one private physics client with a ground plane and a wheeled robot."""

from __future__ import annotations

import contextlib
import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from delay_comp_ros.core.errors import ConfigError

#: model names shipped with the engine's data package, and their file in it
SHIPPED_MODELS = {"husky": "husky/husky.urdf"}
#: revolute (continuous) joints, in PyBullet's joint-type numbering
JOINT_REVOLUTE = 0
MISSING = (
    "plant: the physics plant needs the pybullet package, which is not installed; "
    "give plant kinematic or install requirements/base.txt"
)


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Silence the engine's own C-level prints (build banner, importer warnings) on fd 1 and 2."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def bullet() -> Any:
    """The pybullet module (imported quietly: it prints its build time on import)."""
    if "pybullet" not in sys.modules:
        try:
            with quiet():
                import pybullet  # noqa: F401
        except ImportError:
            raise ConfigError(MISSING) from None
    return sys.modules["pybullet"]


def model_path(model: str) -> Path:
    """A shipped model's URDF (``husky``) or a URDF file, checked to exist and to parse."""
    if model in SHIPPED_MODELS:
        try:
            import pybullet_data
        except ImportError:
            raise ConfigError(MISSING) from None

        path = Path(pybullet_data.getDataPath()) / SHIPPED_MODELS[model]
    else:
        path = Path(model).expanduser()
    if not path.is_file():
        raise ConfigError(
            f"model: {model!r} not accepted (no such file); give "
            f"{' or '.join(SHIPPED_MODELS)} or the path of a URDF file"
        )
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(
            f"model: {str(path)!r} not accepted (not valid XML: {exc}); give a URDF file"
        ) from None
    if root.tag != "robot":
        raise ConfigError(
            f"model: {str(path)!r} not accepted (root element <{root.tag}>, not <robot>); "
            "give a URDF file"
        )
    return path


class World:
    """A DIRECT-mode PyBullet client: gravity, a plane, the robot at a planar pose."""

    def __init__(self, path: Path, time_step: float, pose: tuple[float, float, float]) -> None:
        pb = self.pb = bullet()
        import pybullet_data

        self.client = pb.connect(pb.DIRECT)
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setTimeStep(time_step, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        with quiet():
            pb.loadURDF(str(Path(pybullet_data.getDataPath()) / "plane.urdf"), physicsClientId=c)
            orientation = pb.getQuaternionFromEuler((0.0, 0.0, pose[2]))
            try:
                self.robot = pb.loadURDF(
                    str(path),
                    (pose[0], pose[1], 0.0),
                    orientation,
                    flags=pb.URDF_USE_IMPLICIT_CYLINDER,
                    physicsClientId=c,
                )
            except pb.error:
                self.robot = -1
        if self.robot < 0:
            self.close()
            raise ConfigError(
                f"model: {str(path)!r} not accepted (the engine could not load it); "
                "give a URDF file of a wheeled robot"
            )

    def joints(self) -> list[tuple[int, str, tuple[float, float, float], tuple[float, ...]]]:
        """Revolute joints: index, name, position in the parent's frame, joint axis."""
        pb, out = self.pb, []
        for j in range(pb.getNumJoints(self.robot, physicsClientId=self.client)):
            info = pb.getJointInfo(self.robot, j, physicsClientId=self.client)
            if info[2] == JOINT_REVOLUTE:
                out.append((j, info[1].decode(), tuple(info[14]), tuple(info[13])))
        return out

    def wheel_radius(self, joint: int) -> float:
        """Radius of the cylinder (or sphere) collision shape of a joint's child link, 0 if none."""
        for shape in self.pb.getCollisionShapeData(self.robot, joint, physicsClientId=self.client):
            geometry, dims = shape[2], shape[3]
            if geometry == self.pb.GEOM_CYLINDER:
                return float(dims[1])
            if geometry == self.pb.GEOM_SPHERE:
                return float(dims[0])
        return 0.0

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if getattr(self, "client", -1) >= 0:
            with contextlib.suppress(Exception):
                self.pb.disconnect(physicsClientId=self.client)
            self.client = -1
