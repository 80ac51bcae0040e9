"""One PyBullet client per world (DIRECT), with its functions looked up once.

``pybullet_utils.BulletClient`` builds a new ``functools.partial`` (after an ``inspect.isbuiltin``
check) on every attribute access; a robot makes ~120 such calls per tick (20 physics substeps of
pose, velocity, force, torque and step). This subclass keeps each bound function after its first use,
so the calls and hence the physics are exactly the same, without that overhead.
"""
from __future__ import annotations

import pybullet
from pybullet_utils.bullet_client import BulletClient


class Client(BulletClient):
    def __getattr__(self, name):
        attribute = super().__getattr__(name)
        if name != "disconnect" and callable(attribute):  # disconnect also marks the client closed
            self.__dict__[name] = attribute  # found directly from now on; __getattr__ is not asked again
        return attribute


def direct() -> Client:
    """A new physics server in this process (no GUI, no shared memory)."""
    return Client(connection_mode=pybullet.DIRECT)
