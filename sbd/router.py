"""``sbd router --listen EP``: a Zenoh router (a Python process in router mode is a working router;
there is no zenohd on PyPI — docs/ZENOH.md §1).

Secure (docs/SECURITY.md): ``--tls DIR`` listens on TLS only with mutual authentication (the certificates of
``sbd security init``), ``--acl FILE`` enforces the access control ``sbd security acl`` prints (default deny),
``--users FILE`` asks every client for a user name and password of that dictionary."""
from __future__ import annotations

import argparse
import secrets
import threading

from common.bus import BusConfig, UserPassword, open_session, tls_endpoints
from common.log import get_logger, setup_logging
from common.service import install_signal_handlers

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def config(listen: list[str], connect: list[str], tls: str | None = None, acl: str | None = None,
           users: str | None = None, verify_name: bool = True) -> BusConfig:
    """The router's bus: plain, or with TLS (``tls``: a directory of ``sbd security init``), access control
    (``acl``: a JSON file) and usrpwd (``users``: a dictionary file)."""
    from sbd import security

    if acl is not None and tls is None and users is None:
        raise security.SecurityError("--acl needs --tls or --users: its rules name clients by certificate "
                                     "or by user name")
    return BusConfig(mode="router", listen=listen, connect=connect,
                     tls=security.tls_for(tls, security.ROUTER, verify_name) if tls else None,
                     # a router's own user and password are for the routers it connects to
                     usrpwd=UserPassword(security.ROUTER, secrets.token_urlsafe(18), users) if users else None,
                     acl=security.load_acl(acl) if acl else None)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd router", description=__doc__)
    parser.add_argument("--listen", action="append", metavar="EP",
                        help=f"endpoint to listen on, repeatable (default {DEFAULT_ENDPOINT}; tls/ with --tls)")
    parser.add_argument("--connect", action="append", default=[], metavar="EP", help="another router")
    parser.add_argument("--tls", metavar="DIR", help="mutual TLS only, with the certificates of DIR "
                        "(sbd security init)")
    parser.add_argument("--acl", metavar="FILE", help="access control to enforce (sbd security acl > FILE)")
    parser.add_argument("--users", metavar="FILE", help="usrpwd dictionary of user:password lines")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    log = get_logger("sbd.router")
    install_signal_handlers()
    cfg = config(args.listen or [DEFAULT_ENDPOINT], args.connect, args.tls, args.acl, args.users)
    session = open_session(cfg)
    try:
        listen = tls_endpoints(cfg.listen, "listen") if cfg.tls else cfg.listen
        log.info("router listening on %s%s%s", ", ".join(listen), " (mutual TLS)" if args.tls else "",
                 f", access control {args.acl}" if args.acl else "")
        threading.Event().wait()
    finally:
        session.close()
    return 0
