"""Files shipped beside the code: the default configs and the JSON schemas of the messages.

A checkout keeps them in ``config/`` and ``docs/schemas/``; a built wheel carries the same
files as ``grasp_daemon/data/config`` and ``grasp_daemon/data/schemas`` (pyproject's
package-dir maps them), so there is one copy of each and both a wheel and a checkout
(or editable install) find theirs here.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def _shipped(packaged: str, checkout: str) -> Path:
    inside = PACKAGE_DIR / "data" / packaged
    return inside if inside.is_dir() else PACKAGE_DIR.parent / checkout


def config_dir() -> Path:
    return _shipped("config", "config")


def schema_dir() -> Path:
    return _shipped("schemas", "docs/schemas")


def default_config_path() -> Path:
    return config_dir() / "default.yaml"
