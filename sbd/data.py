"""``sbd data``: the matcher's datasets — list, show, export (MessagePack or CSV), import, remove, restore.

Offline on a data directory (``--data-dir DIR``), or online through a running matcher's queryables
(``--robot R [--connect EP]``), which keeps that matcher's training in step. Removing only moves a dataset
to the trash; ``restore`` brings it back.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

from common import messages
from sbd.router import DEFAULT_ENDPOINT


class Offline:
    def __init__(self, data_dir: str) -> None:
        from services.matcher.datasets import DatasetStore

        self.store = DatasetStore(data_dir)

    def ls(self) -> list[dict]:
        from services.matcher.datasets import DatasetError

        out = []
        for name in self.store.list():
            try:
                ds = self.store.load(name)
            except DatasetError as exc:
                out.append({"name": name, "error": str(exc)})
                continue
            out.append({"name": name, "features": ds.kind, "frames": len(ds), "seconds": round(ds.seconds, 3),
                        "actions": sum(len(v) for v in ds.actions.values())})
        return out

    def export(self, name: str) -> dict:
        return self.store.export(name)

    def import_(self, data: dict) -> str:
        return self.store.import_(data, time.time())

    def rm(self, name: str) -> str:
        return self.store.remove(name, time.time())

    def restore(self, name: str, folder: str | None) -> str:
        return self.store.restore(name, folder)

    def trash(self) -> list[dict]:
        return self.store.trash()

    def close(self) -> None:
        pass


class Remote:
    """The queryables ``srv/<service>/<robot>/<op>`` of a running service, from a client session."""

    service = "matcher"

    def __init__(self, robot: str, session: str, connect: list[str]) -> None:
        from common.bus import Bus, BusConfig

        self.bus = Bus(BusConfig(session=session, mode="client", connect=connect))
        self.robot = robot

    def _call(self, op: str, request: dict | None = None) -> Any:
        return self.bus.call(self.bus.keys.srv(self.service, self.robot, op), request or {}, timeout=10.0)

    def close(self) -> None:
        self.bus.close()


def add_location(parser: argparse.ArgumentParser, what: str) -> None:
    """``--data-dir DIR`` (offline) or ``--robot R [--session S] [--connect EP] [--tls DIR]`` (a running
    service; ``--tls``: as the lab operator, docs/SECURITY.md §3)."""
    from sbd import security

    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--data-dir", help=f"a {what}'s data directory (offline)")
    where.add_argument("--robot", help=f"ask the running {what} of this robot (online)")
    parser.add_argument("--session", default="default")
    parser.add_argument("--connect", action="append", metavar="EP", help=f"default {DEFAULT_ENDPOINT}")
    security.add_operator_tls(parser)


class Online(Remote):

    def ls(self) -> list[dict]:
        return self._call("datasets")["datasets"]

    def export(self, name: str) -> dict:
        return self._call("export", {"name": name})

    def import_(self, data: dict) -> str:
        return self._call("import", {"data": data})["name"]

    def rm(self, name: str) -> str:
        return self._call("remove", {"name": name})["trash"]

    def restore(self, name: str, folder: str | None) -> str:
        return self._call("restore", {"name": name, **({"folder": folder} if folder else {})})["restored"]

    def trash(self) -> list[dict]:
        return self._call("trash")["trash"]


def write_csv(data: dict, out) -> None:
    """One row per frame: t, the leader's and follower's state columns, the actions pressed at that tick."""
    frames = data["frames"]
    if data["features"] == "planar":
        lead_cols = [f"leader_{c}" for c in ("x", "y", "theta")]
        fol_cols = [f"follower_{c}" for c in ("x", "y", "theta")]
    else:
        lead_cols = [f"leader_{n}" for n in data["leader_names"]]
        fol_cols = [f"follower_{n}" for n in data["follower_names"]]
    actions = {int(k): v for k, v in frames["actions"]}
    weights = data.get("weights")
    writer = csv.writer(out)
    writer.writerow(["frame", "t", *lead_cols, *fol_cols, "actions", "weight"])
    for i, t in enumerate(frames["t"]):
        writer.writerow([i, repr(t), *map(repr, frames["leader"][i]), *map(repr, frames["follower"][i]),
                         " ".join(actions.get(i, [])), repr(weights[i]) if weights else "1.0"])


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd data", description=__doc__)
    add_location(parser, "matcher")
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("ls", help="list the datasets")
    for name in ("show", "rm"):
        sub.add_parser(name).add_argument("name")
    p = sub.add_parser("export", help="write a dataset (MessagePack, or CSV with --csv)")
    p.add_argument("name")
    p.add_argument("--csv", action="store_true")
    p.add_argument("--out", help="file (default: standard output)")
    sub.add_parser("import", help="add an exported dataset (a new name)").add_argument("file")
    p = sub.add_parser("restore", help="bring a dataset back from the trash")
    p.add_argument("name")
    p.add_argument("--folder", help="trash folder (default: the newest that has it)")
    sub.add_parser("trash", help="list the trash")
    args = parser.parse_args(argv)

    store = Offline(args.data_dir) if args.data_dir else Online(args.robot, args.session,
                                                                 args.connect or [DEFAULT_ENDPOINT])

    def own() -> None:
        if args.cmd == "ls":
            rows = store.ls()
            for r in rows:
                print(f"{r['name']}  {r.get('features', '?'):7} {r.get('frames', 0):7d} frames "
                      f"{r.get('seconds', 0):8.1f} s  {r.get('actions', 0)} actions {r.get('error', '')}".rstrip())
            if not rows:
                print("no datasets")
        elif args.cmd == "show":
            data = store.export(args.name)
            summary = {k: v for k, v in data.items() if k not in ("frames", "weights")}
            summary["frames"] = len(data["frames"]["t"])
            summary["actions"] = data["frames"]["actions"]
            print(json.dumps(summary, indent=2, default=str))
        elif args.cmd == "export":
            data = store.export(args.name)
            if args.csv:
                with (open(args.out, "w", newline="") if args.out else sys.stdout) as fh:
                    write_csv(data, fh)
            else:
                blob = messages.pack(data)
                if args.out:
                    Path(args.out).write_bytes(blob)
                else:
                    sys.stdout.buffer.write(blob)
        elif args.cmd == "import":
            data = messages.unpack(Path(args.file).read_bytes(), messages.MAX_DATASET_PAYLOAD)
            print(store.import_(data))

    return run("sbd data", store, args, own)


def run(prog: str, store: Any, args: argparse.Namespace, own: Callable[[], None]) -> int:
    """The commands every store has (``rm``, ``restore``, ``trash``), ``own`` for the others; a store's error is
    printed as ``<prog>: error: ...`` (exit 1), and the store is closed."""
    try:
        if args.cmd == "rm":
            print(f"moved to the trash: {store.rm(args.name)}")
        elif args.cmd == "restore":
            print(f"restored {store.restore(args.name, args.folder)}")
        elif args.cmd == "trash":
            for item in store.trash():
                print(f"{item['folder']}: {' '.join(item['names'])}")
        else:
            own()
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    finally:
        store.close()
    return 0
