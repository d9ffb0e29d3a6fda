"""Isotropic Coulomb friction at the wheels' ground contacts, in place of the engine's own."""

from __future__ import annotations

import math
from typing import Any

#: how the wheels' ground contacts take friction: the engine's own, or ``IsotropicTyres``
CONTACTS = ("engine", "isotropic")


class IsotropicTyres:
    """Each wheel contact pushes back on its slip velocity v_s (the wheel surface's velocity
    over the ground) with the force -mu N v_s / max(|v_s|, slip_velocity): the same in every
    direction, so the robot turns alike at every heading. The engine's own friction does not:
    its friction directions are fixed in the world, and a skid-steer base's turn rate under one
    command then depends on its heading with a period of 90 deg (docs/physics.md).

    mu is each wheel's lateral friction in the model; the engine's friction at the wheels is
    set to 0, so that it keeps only the contacts' normal forces. ``apply`` before every engine
    step.
    """

    def __init__(self, world: Any, wheels: list[int], slip_velocity: float) -> None:
        pb, self.world = world.pb, world
        self.wheels = list(wheels)
        self.slip_velocity = float(slip_velocity)
        self.mu: dict[int, float] = {}
        for j in self.wheels:
            self.mu[j] = float(pb.getDynamicsInfo(world.robot, j, physicsClientId=world.client)[1])
            pb.changeDynamics(
                world.robot,
                j,
                lateralFriction=0.0,
                spinningFriction=0.0,
                rollingFriction=0.0,
                physicsClientId=world.client,
            )
        self._world_frame = pb.WORLD_FRAME

    def apply(self) -> None:
        """The friction force of every wheel contact, for the next engine step."""
        w = self.world
        pb, robot, client = w.pb, w.robot, w.client
        states = pb.getLinkStates(robot, self.wheels, computeLinkVelocity=1, physicsClientId=client)
        links = {j: s for j, s in zip(self.wheels, states, strict=True)}
        eps = self.slip_velocity
        for c in pb.getContactPoints(bodyA=robot, physicsClientId=client):
            state = links.get(c[3])
            normal_force = c[9]
            if state is None or normal_force <= 0.0:
                continue
            (px, py, pz), (nx, ny, nz) = c[5], c[7]
            (cx, cy, cz), (vx, vy, vz), (wx, wy, wz) = state[0], state[6], state[7]
            rx, ry, rz = px - cx, py - cy, pz - cz
            sx = vx + wy * rz - wz * ry  # the wheel surface's velocity at the contact
            sy = vy + wz * rx - wx * rz
            sz = vz + wx * ry - wy * rx
            along = sx * nx + sy * ny + sz * nz
            sx, sy, sz = sx - along * nx, sy - along * ny, sz - along * nz
            scale = -self.mu[c[3]] * normal_force / max(math.sqrt(sx * sx + sy * sy + sz * sz), eps)
            pb.applyExternalForce(
                robot,
                c[3],
                (scale * sx, scale * sy, scale * sz),
                (px, py, pz),
                self._world_frame,
                physicsClientId=client,
            )
