"""Files shipped beside the code: the default configs, the JSON schemas of the messages, the
ROS 2 message definitions and the ROS 2 launch file.

A checkout keeps them in ``config/``, ``docs/schemas/``, ``ros2/grasp_daemon_msgs/msg/`` and
``ros2/launch/``; a built wheel carries the same files as ``grasp_daemon/data/config``,
``.../schemas``, ``.../ros2_msgs`` and ``.../ros2_launch`` (pyproject's
package-dir maps them), so there is one copy of each and both a wheel and a checkout
(or editable install) find theirs here.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]  # grasp_daemon/


def _shipped(packaged: str, checkout: str) -> Path:
    inside = PACKAGE_DIR / "data" / packaged
    return inside if inside.is_dir() else PACKAGE_DIR.parent / checkout


def config_dir() -> Path:
    return _shipped("config", "config")


def schema_dir() -> Path:
    return _shipped("schemas", "docs/schemas")


def ros2_msg_dir() -> Path:
    """The .msg files of the grasp_daemon_msgs ROS 2 package (ros2/grasp_daemon_msgs/msg in a checkout)."""
    return _shipped("ros2_msgs", "ros2/grasp_daemon_msgs/msg")


def ros2_launch_file() -> Path:
    """The ROS 2 launch file that starts the daemon under rmw_zenoh (ros2/launch in a checkout)."""
    return _shipped("ros2_launch", "ros2/launch") / "grasp_daemon.launch.py"


def default_config_path() -> Path:
    return config_dir() / "default.yaml"
