"""``sbd bench <name>``: reproducible benchmarks that print their figures beside a baseline."""
from __future__ import annotations

import sys

BENCHES = {
    "bus": "sbd.bench.bus:main",
    "matcher": "services.matcher.bench:main",
    "blend": "sbd.bench.blend:main",
    "tracker": "services.tracker.bench:main",
    "faults": "sbd.bench.faults:main",
    "latency": "sbd.bench.latency:main",
    "scale": "sbd.bench.scale:main",
    "style": "sbd.bench.style:main",
    "motions": "sbd.bench.motions:main",
    "ik": "sbd.bench.ik:main",
    "touch": "sbd.bench.touch:main",
    "speech": "sbd.bench.speech:main",
    "imitation": "sbd.bench.imitate:main",
    "press": "sbd.bench.press:main",
}


def main(argv: list[str]) -> int:
    from sbd.registry import load

    if not argv or argv[0] in ("-h", "--help") or argv[0] not in BENCHES:
        print("usage: sbd bench <name> [options]\nbenchmarks: " + ", ".join(BENCHES),
              file=sys.stderr if argv and argv[0] not in ("-h", "--help") else sys.stdout)
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    return load(BENCHES[argv[0]])(argv[1:])
