"""Optional parts of grasp-daemon and the extras that install them.

The core (Zenoh, perception, detectors, the publish executor) needs no physics engine;
the simulator (``grasp_daemon.sim``, the ``pybullet`` executor, ``sim-camera``,
``benchmark``, ``dataset``, ``demo``) needs pybullet, installed by ``grasp-daemon[sim]``.
pybullet publishes wheels only up to Python 3.11, so on a newer Python the extra leaves
it out (pyproject's marker) and the message here says what to do instead.
``input: realsense`` needs pyrealsense2, installed by ``grasp-daemon[realsense]``.
"""

from __future__ import annotations

import importlib.util
import sys

SIM_EXTRA = "sim"
FOXGLOVE_EXTRA = "foxglove"
REALSENSE_EXTRA = "realsense"
# top-level module -> the extra that installs it
OPTIONAL_MODULES: dict[str, str] = {"pybullet": SIM_EXTRA, "pybullet_data": SIM_EXTRA, "foxglove": FOXGLOVE_EXTRA,
                                   "pyrealsense2": REALSENSE_EXTRA}
# the newest Python that pybullet publishes wheels for
PYBULLET_WHEELS_UP_TO = (3, 11)


class MissingExtra(Exception):
    """Something was asked for that needs an optional dependency which is not installed."""

    def __init__(self, what: str, module: str):
        self.what = what
        self.module = module
        super().__init__(missing_extra_message(what, module))


def missing_extra_message(what: str, module: str) -> str:
    """One line: what needs which module, and the extra (or other way) that installs it."""
    extra = OPTIONAL_MODULES.get(module, SIM_EXTRA)
    message = f"{what} needs {module}, which is not installed: pip install 'grasp-daemon[{extra}]'"
    if module in ("pybullet", "pybullet_data") and sys.version_info[:2] > PYBULLET_WHEELS_UP_TO:
        here = f"{sys.version_info.major}.{sys.version_info.minor}"
        message = (
            f"{what} needs {module}, which is not installed; pybullet has no wheel for Python {here}, so "
            f"grasp-daemon[{extra}] brings it only on Python 3.11: use Python 3.11 with "
            f"pip install 'grasp-daemon[{extra}]', or build it here with pip install pybullet "
            "(a long source build that needs a C++ compiler)"
        )
    if module == "pyrealsense2":
        message += (" (Intel publishes pyrealsense2 wheels for Linux x86_64 on Python 3.11-3.13; elsewhere build "
                    "librealsense with -DBUILD_PYTHON_BINDINGS=ON)")
    return message


def simulator_available() -> bool:
    return importlib.util.find_spec("pybullet") is not None


def require_simulator(what: str) -> None:
    """Raise :class:`MissingExtra` naming ``what`` when pybullet is not installed."""
    if not simulator_available():
        raise MissingExtra(what, "pybullet")


def missing_optional_module(exc: BaseException) -> str | None:
    """The optional module whose absence raised ``exc``, or None for any other error."""
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        root = exc.name.split(".")[0]
        if root in OPTIONAL_MODULES:
            return root
    return None
