"""Robot platforms and worlds in PyBullet: one BulletClient (DIRECT) per robot process."""
