"""``sbd router --listen EP``: a Zenoh router (a Python process in router mode is a working router;
there is no zenohd on PyPI — docs/ZENOH.md §1)."""
from __future__ import annotations

import argparse
import threading

from common.bus import BusConfig, open_session
from common.log import get_logger, setup_logging
from common.service import install_signal_handlers

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd router", description=__doc__)
    parser.add_argument("--listen", action="append", metavar="EP",
                        help=f"endpoint to listen on, repeatable (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--connect", action="append", default=[], metavar="EP", help="another router")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    log = get_logger("sbd.router")
    install_signal_handlers()
    listen = args.listen or [DEFAULT_ENDPOINT]
    session = open_session(BusConfig(mode="router", listen=listen, connect=args.connect))
    try:
        log.info("router listening on %s", ", ".join(listen))
        threading.Event().wait()
    finally:
        session.close()
    return 0
