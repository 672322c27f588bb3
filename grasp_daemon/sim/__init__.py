"""PyBullet simulation: the tabletop scene, the simulated camera and the simulated gripper."""

import os
import sys


def _import_pybullet_quietly() -> None:
    # pybullet prints its build time on the C-level stdout when imported; send that line to
    # stderr so stdout stays the program's own output (pose lines, tables, listings).
    sys.stdout.flush()
    saved_stdout = os.dup(1)
    try:
        os.dup2(2, 1)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved_stdout, 1)
        os.close(saved_stdout)


_import_pybullet_quietly()
