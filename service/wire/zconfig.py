"""zenoh session configuration: loopback peer by default, endpoints and a config file as options.

Multicast scouting and gossip are off unless asked for: on loopback they only slow the session's opening,
and across machines the endpoints (or a zenoh router) say where to connect.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Sequence
from pathlib import Path

import zenoh

from service.wire.keys import DEFAULT_ENDPOINT, DEFAULT_PORT

__all__ = ["DEFAULT_ENDPOINT", "DEFAULT_PORT", "free_port", "make_config"]


def make_config(*, mode: str = "peer", listen: Sequence[str] = (), connect: Sequence[str] = (),
                config_file: str | Path | None = None, scouting: bool | None = None) -> zenoh.Config:
    """A zenoh Config: the file's settings (if any), then the given mode and endpoints on top.

    ``scouting=None`` keeps a config file's scouting settings and turns scouting off without a file.
    """
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if listen or not config_file:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if scouting is False or (scouting is None and not config_file):
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
    elif scouting:
        conf.insert_json5("scouting/multicast/enabled", "true")
        conf.insert_json5("scouting/gossip/enabled", "true")
    return conf


def free_port() -> int:
    """A free TCP port on the loopback interface (for a daemon the tests, benchmarks or the demo start)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
