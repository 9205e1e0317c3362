"""zenoh session configuration: loopback peer by default, endpoints and a config file as options.

Multicast scouting and gossip are off unless asked for: on loopback they only slow the session's opening,
and across machines the endpoints (or a zenoh router) say where to connect.
"""

from __future__ import annotations

import argparse
import json
import socket
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where a session is made: the CLI's parser and a one-shot plan do not load zenoh
    import zenoh

from service.wire.keys import DEFAULT_ENDPOINT, DEFAULT_PORT

__all__ = ["DEFAULT_ENDPOINT", "DEFAULT_PORT", "free_port", "make_config"]


def make_config(*, mode: str = "peer", listen: Sequence[str] = (), connect: Sequence[str] = (),
                config_file: str | Path | None = None, scouting: bool | None = None) -> zenoh.Config:
    """A zenoh Config: the file's settings (if any), then the given mode and endpoints on top.

    ``scouting=None`` keeps a config file's scouting settings and turns scouting off without a file.
    """
    import zenoh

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


def add_session_options(parser: argparse.ArgumentParser, *, serve: bool) -> None:
    """The zenoh flags, defined once: ``--connect``, ``--zenoh-config``, ``--mode`` for every process; the daemon
    (``serve``) also ``--listen`` and ``--scouting``. A daemon is a peer and listens on the default endpoint; a
    client is a zenoh client of the default endpoint (it reaches the daemon directly or through a router)."""
    if serve:
        parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                            help=f"zenoh endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT})")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint to connect to (a router)" if serve else
                        f"the daemon's (or a router's) endpoint (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--zenoh-config", metavar="FILE", help="a zenoh JSON5 config file (flags go on top of it)")
    modes, default = (("peer", "router", "client"), "peer") if serve else (("client", "peer"), "client")
    parser.add_argument("--mode", choices=modes, default=default, help=f"zenoh mode ({default})")
    if serve:
        parser.add_argument("--scouting", action="store_true", help="enable multicast scouting and gossip")


def session_options(args: argparse.Namespace, *, serve: bool) -> dict:
    """The flags of ``add_session_options`` as ``make_config``'s keywords (``listen`` only for the daemon)."""
    config_file = Path(args.zenoh_config) if args.zenoh_config else None
    out: dict = {"mode": args.mode, "config_file": config_file}
    if serve:
        out["listen"] = args.listen if args.listen is not None else ([] if config_file else [DEFAULT_ENDPOINT])
        out["connect"] = args.connect or []
        out["scouting"] = True if args.scouting else None
    else:
        out["connect"] = args.connect or [DEFAULT_ENDPOINT]
    return out
