"""Opening Zenoh sessions from the config's settings."""

from __future__ import annotations

import json

import zenoh

from grasp_daemon.config import ZenohSettings


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(settings.mode))
    config.insert_json5("listen/endpoints", json.dumps(settings.listen))
    config.insert_json5("connect/endpoints", json.dumps(settings.connect))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    return config


def open_session(settings: ZenohSettings) -> zenoh.Session:
    return zenoh.open(zenoh_config(settings))
