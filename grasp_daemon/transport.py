"""Opening Zenoh sessions from the config's settings."""

from __future__ import annotations

import json
import logging
import threading
import time

import zenoh

from grasp_daemon.config import ZenohSettings
from grasp_daemon.protocol import FRAME_ENCODING

log = logging.getLogger(__name__)


# A lost link (router or daemon restarted) is retried at least every second, so
# traffic flows again within about a second of the other end being back.
RECONNECT_PERIOD_MAX_MS = 1000


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(settings.mode))
    config.insert_json5("listen/endpoints", json.dumps(settings.listen))
    config.insert_json5("connect/endpoints", json.dumps(settings.connect))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    config.insert_json5(
        "connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": RECONNECT_PERIOD_MAX_MS, "period_increase_factor": 2})
    )
    if settings.tls is not None:
        tls = settings.tls
        for key, value in {
            "root_ca_certificate": str(tls.root_ca_certificate),
            "listen_certificate": str(tls.certificate),
            "listen_private_key": str(tls.private_key),
            "connect_certificate": str(tls.certificate),
            "connect_private_key": str(tls.private_key),
            "enable_mtls": tls.mutual,
        }.items():
            config.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    if settings.auth is not None:
        auth = settings.auth
        for key, value in {"user": auth.user, "password": auth.password(), "dictionary_file":
                           None if auth.dictionary_file is None else str(auth.dictionary_file)}.items():
            if value is not None:
                config.insert_json5(f"transport/auth/usrpwd/{key}", json.dumps(value))
    if settings.access_control is not None:
        config.insert_json5("access_control", json.dumps(settings.access_control))
    if settings.mode == "client":
        # A client has no link without its router/daemon: wait for it (retrying) instead of
        # failing at once, so the processes of a topology can be started in any order.
        config.insert_json5("connect/timeout_ms", "-1")
    return config


class TransportError(RuntimeError):
    """The Zenoh session could not be opened (an endpoint in use, a malformed locator...)."""


def check_zenoh_settings(settings: ZenohSettings) -> str | None:
    """Zenoh's own objection to the settings (e.g. a malformed access_control section), or None."""
    try:
        zenoh_config(settings)
    except zenoh.ZError as exc:
        return str(exc).split(" at /")[0]
    return None


def open_session(settings: ZenohSettings) -> zenoh.Session:
    if settings.mode == "client":
        log.info("connecting to %s (waiting until it is reachable)", ", ".join(settings.connect))
    try:
        return zenoh.open(zenoh_config(settings))
    except zenoh.ZError as exc:
        # Zenoh's message ends with Rust source locations that mean nothing to a user.
        problem = str(exc).split(" at /")[0]
        raise TransportError(f"cannot open the Zenoh session (mode {settings.mode}, listen {settings.listen}, "
                             f"connect {settings.connect}): {problem}") from None


# Zenoh sends puts asynchronously: closing right after the last put can lose it.
CLOSE_LINGER_S = 0.5


def close_after_sending(session: zenoh.Session) -> None:
    """Close a session that has just published, giving its queued samples time to leave."""
    time.sleep(CLOSE_LINGER_S)
    session.close()


def declare_frame_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher for RGB-D frames.  Zenoh's default congestion control drops a sample whose
    fragments don't fit the transmission queue at once, which large frames hit under load;
    blocking instead is safe because the daemon's subscriber only swaps a reference."""
    return session.declare_publisher(
        key, encoding=zenoh.Encoding(FRAME_ENCODING), congestion_control=zenoh.CongestionControl.BLOCK
    )


def wait_for_subscriber(publisher: zenoh.Publisher, timeout_s: float, stop: threading.Event) -> bool:
    """Wait until some subscriber matches the publisher's key (samples put before that are lost)."""
    deadline = time.monotonic() + timeout_s
    while not publisher.matching_status.matching and time.monotonic() < deadline and not stop.is_set():
        stop.wait(0.05)
    if not publisher.matching_status.matching:
        log.warning("no subscriber on %s after %.1f s; publishing anyway", publisher.key_expr, timeout_s)
        return False
    return True
