"""The velocity servo every simulated body uses: forces and a yaw torque that pull the body's planar
velocity towards a commanded (forward m/s, yaw rad/s), so contacts, walls and teammates act on it."""
from __future__ import annotations

import math

import pybullet


def push(bc, body: int, pos, yaw: float, lin, ang, v: float, w: float, mass: float, inertia_z: float,
         gain: float) -> None:
    """Apply one physics step's servo force and torque to ``body`` (its state: pos, yaw, lin, ang)."""
    fx = mass * gain * (v * math.cos(yaw) - lin[0])
    fy = mass * gain * (v * math.sin(yaw) - lin[1])
    bc.applyExternalForce(body, -1, [fx, fy, 0.0], pos, pybullet.WORLD_FRAME)
    bc.applyExternalTorque(body, -1, [0.0, 0.0, inertia_z * gain * (w - ang[2])], pybullet.WORLD_FRAME)
