"""The Foxglove live view: an observer that shows what the daemon sees, segments and proposes.

With ``foxglove.enabled`` in the config the daemon serves the Foxglove WebSocket protocol
(and/or writes an MCAP file) through the official foxglove-sdk; see docs/foxglove.md.

* ``channels``: the topics and their schemas;
* ``messages``: one processed frame as Foxglove messages (image, annotations, cloud, 3-D grippers, transform);
* ``observer``: the ``grasp_daemon_frame_processed`` observer that logs them, only to channels someone listens to.

This module imports nothing from foxglove-sdk, so the daemon loads it without the extra; the
config refuses ``foxglove.enabled`` with "pip install 'grasp-daemon[foxglove]'" when it is missing.
"""

from __future__ import annotations

from grasp_daemon.hookspecs import hookimpl


@hookimpl
def grasp_daemon_observers(config):
    if not config.foxglove.enabled:
        return []
    from grasp_daemon_plugins.foxglove.observer import FoxgloveObserver

    return [FoxgloveObserver(config.foxglove, finger_depth=config.gripper.finger_depth)]
