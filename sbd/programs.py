"""``sbd programs``: motion programs — list, show, export (JSON or CSV), import, remove, restore (docs/MOTIONS.md §2).

The shape of ``sbd data``: offline on a motions data directory (``--data-dir DIR``, e.g. ``data/arm1/motions``),
or online through a running motions service's queryables (``--robot R [--connect EP]``), which keeps that
service's store in step. Export writes the current version (or ``--version V``); import stores it as a new
program, so a program moves between labs. Removing only moves a program to the trash; ``restore`` brings it back.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from sbd.data import Remote, add_location, run
from sbd.router import DEFAULT_ENDPOINT



def export_text(program: dict, fmt: str) -> str:
    """A program map (the ``get`` format) as its export text: JSON, or CSV (``program.to_csv``)."""
    from services.motions.program import parse_program, to_csv

    return to_csv(parse_program(program)) if fmt == "csv" else json.dumps(program)


class Offline:
    def __init__(self, data_dir: str) -> None:
        from services.motions.store import ProgramStore

        if not Path(data_dir).is_dir():
            raise ValueError(f"--data-dir: {data_dir!r} is not a directory")
        self.store = ProgramStore(data_dir)
        for report in self.store.load_all():
            if report.problems:
                print(f"sbd programs: {report.name}: {'; '.join(report.problems)}", file=sys.stderr)

    def ls(self) -> list[dict]:
        return [h.summary() for _, h in sorted(self.store.programs.items())]

    def get(self, name: str, version: int | None) -> dict:
        h = self.store.get(name)
        v = h.current if version is None else version
        if v not in h.versions:
            raise ValueError(f"--version: {name} has no version {v}")
        return {"program": h.versions[v].as_dict(), "version": v, "versions": sorted(h.versions),
                "current": h.current, "played": h.played.get(v, [])}

    def export(self, name: str, fmt: str, version: int | None) -> str:
        if version is None:
            return self.store.export(name, fmt)
        return export_text(self.get(name, version)["program"], fmt)

    def import_(self, text: str, fmt: str, name: str | None) -> dict:
        return self.store.import_(text, time.time(), fmt, name).summary()

    def rm(self, name: str) -> str:
        return self.store.delete(name, time.time())

    def restore(self, name: str, folder: str | None) -> str:
        return self.store.restore(name, folder).name

    def trash(self) -> list[dict]:
        return self.store.trash()

    def close(self) -> None:
        pass


class Online(Remote):
    service = "motions"

    def ls(self) -> list[dict]:
        return self._call("list")["programs"]

    def get(self, name: str, version: int | None) -> dict:
        return self._call("get", {"name": name, **({"version": version} if version is not None else {})})

    def export(self, name: str, fmt: str, version: int | None) -> str:
        if version is None:
            return self._call("export", {"name": name, "format": fmt})["data"]
        return export_text(self.get(name, version)["program"], fmt)

    def import_(self, text: str, fmt: str, name: str | None) -> dict:
        return self._call("import", {"data": text, "format": fmt, **({"name": name} if name else {})})

    def rm(self, name: str) -> str:
        return self._call("delete", {"name": name})["trash"]

    def restore(self, name: str, folder: str | None) -> str:
        return self._call("restore", {"name": name, **({"folder": folder} if folder else {})})["name"]

    def trash(self) -> list[dict]:
        return self._call("trash")["trash"]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd programs", description=__doc__)
    add_location(parser, "motions service")
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("ls", help="list the programs")
    p = sub.add_parser("show", help="one program's summary, versions and plays")
    p.add_argument("name")
    p.add_argument("--version", type=int)
    sub.add_parser("rm", help="move a program to the trash").add_argument("name")
    p = sub.add_parser("export", help="write a program (JSON, or CSV with --csv)")
    p.add_argument("name")
    p.add_argument("--csv", action="store_true")
    p.add_argument("--version", type=int, help="default: the current version")
    p.add_argument("--out", help="file (default: standard output)")
    p = sub.add_parser("import", help="add an exported program (a taken name gets -2, -3, ...)")
    p.add_argument("file", help="a .json or .csv export ('-': standard input)")
    p.add_argument("--csv", action="store_true", help="CSV (default: told by the file's suffix)")
    p.add_argument("--name", help="store it under this name")
    p = sub.add_parser("restore", help="bring a program back from the trash")
    p.add_argument("name")
    p.add_argument("--folder", help="trash folder (default: the newest that has it)")
    sub.add_parser("trash", help="list the trash")
    args = parser.parse_args(argv)

    try:
        store = Offline(args.data_dir) if args.data_dir else Online(args.robot, args.session,
                                                                     args.connect or [DEFAULT_ENDPOINT])
    except ValueError as exc:
        print(f"sbd programs: error: {exc}", file=sys.stderr)
        return 1
    def own() -> None:
        if args.cmd == "ls":
            rows = store.ls()
            for r in rows:
                print(f"{r['name']}  {r['kind']:9} v{r['version']}/{r['versions']}  {r['points']:6d} points "
                      f"{r['duration']:8.2f} s{'  played on sim' if r.get('sim_played') else ''}")
            if not rows:
                print("no programs")
        elif args.cmd == "show":
            reply = store.get(args.name, args.version)
            prog = reply["program"]
            summary = {k: v for k, v in prog.items() if k not in ("t", "points")}
            summary.update(points=len(prog["t"]), duration=prog["t"][-1], version=reply["version"],
                           versions=reply["versions"], current=reply["current"], played=reply["played"])
            print(json.dumps(summary, indent=2, default=str))
        elif args.cmd == "export":
            text = store.export(args.name, "csv" if args.csv else "json", args.version)
            if args.out:
                Path(args.out).write_text(text)
            else:
                sys.stdout.write(text if text.endswith("\n") else text + "\n")
        elif args.cmd == "import":
            text = sys.stdin.read() if args.file == "-" else Path(args.file).read_text()
            fmt = "csv" if args.csv or args.file.lower().endswith(".csv") else "json"
            print(store.import_(text, fmt, args.name)["name"])

    return run("sbd programs", store, args, own)
