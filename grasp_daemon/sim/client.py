"""One PyBullet DIRECT client per simulated object: several live in one process, none is global."""

from __future__ import annotations

import pybullet

GRAVITY = -9.81  # m/s², along base z


class PybulletClient:
    """Owns a DIRECT client; every PyBullet call goes through :meth:`_call` with its id.
    ``close`` (or leaving the context manager) disconnects it."""

    def __init__(self) -> None:
        self._client = pybullet.connect(pybullet.DIRECT)

    def _call(self, function, *args, **kwargs):
        return function(*args, **kwargs, physicsClientId=self._client)

    def close(self) -> None:
        if self._client >= 0:
            pybullet.disconnect(physicsClientId=self._client)
            self._client = -1

    def __enter__(self):
        return self

    def __exit__(self, *_exc) -> None:
        self.close()
