"""One PyBullet client per world (DIRECT), with its functions looked up once.

``pybullet_utils.BulletClient`` builds a new ``functools.partial`` (after an ``inspect.isbuiltin``
check) on every attribute access; a robot makes ~120 such calls per tick (20 physics substeps of
pose, velocity, force, torque and step). This subclass keeps each bound function after its first use,
so the calls and hence the physics are exactly the same, without that overhead.
"""

from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def quiet(fds: tuple[int, ...] = (1,)):
    """PyBullet's C code prints a banner on import (to stderr) and "argv[0]=" on every connect (to
    stdout) straight to the file descriptors; a command's output (`flexmlfd policy fit`, a benchmark's
    table, `flexmlfd run`'s status) should not carry them. A Python exception raised meanwhile is
    printed after the descriptors are back."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {}
    try:
        for fd in fds:
            try:
                saved[fd] = os.dup(fd)
            except OSError:  # no such stream at all
                continue
            with open(os.devnull, "wb") as null:
                os.dup2(null.fileno(), fd)
        yield
    finally:
        _libc_fflush()  # C stdio buffers what it printed (no terminal): out now, into /dev/null
        for fd, old in saved.items():
            os.dup2(old, fd)
            os.close(old)


def _libc_fflush() -> None:
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


with quiet((1, 2)):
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
    with quiet():
        return Client(connection_mode=pybullet.DIRECT)


def frictionless(bc: Client, body: int) -> None:
    """No friction and no damping on ``body``: a robot's motion is the servo's (sim/servo.py), not
    the contact's."""
    bc.changeDynamics(
        body, -1, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0, linearDamping=0.0, angularDamping=0.0
    )
