"""The velocity servo every simulated body uses: forces and a yaw torque that pull the body's planar
velocity towards a commanded (forward m/s, yaw rad/s), so contacts, walls and teammates act on it."""

from __future__ import annotations

import math

from sim.bullet import pybullet  # imported with its banner kept off stdout


def push(
    bc,
    body: int,
    pos,
    yaw: float,
    lin,
    ang,
    v: float,
    w: float,
    mass: float,
    inertia_z: float,
    gain: float,
    lateral_gain: float | None = None,
) -> None:
    """Apply one physics step's servo force and torque to ``body`` (its state: pos, yaw, lin, ang).
    ``lateral_gain`` (default ``gain``): how hard the servo holds the velocity across the heading at
    zero; a softer one lets a contact push the body sideways, so it slides around what it runs into."""
    c, s = math.cos(yaw), math.sin(yaw)
    if lateral_gain is None or lateral_gain == gain:
        fx = mass * gain * (v * c - lin[0])
        fy = mass * gain * (v * s - lin[1])
    else:
        ga = gain * (v - (c * lin[0] + s * lin[1]))  # along the heading
        gl = -lateral_gain * (-s * lin[0] + c * lin[1])  # across it
        fx = mass * (c * ga - s * gl)
        fy = mass * (s * ga + c * gl)
    bc.applyExternalForce(body, -1, [fx, fy, 0.0], pos, pybullet.WORLD_FRAME)
    bc.applyExternalTorque(body, -1, [0.0, 0.0, inertia_z * gain * (w - ang[2])], pybullet.WORLD_FRAME)
