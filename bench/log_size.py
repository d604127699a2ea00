#!/usr/bin/env python3
"""Flight log size per flight minute: one mocap and one camera dry run (``aaal dry-run``),
``flight.mcap``'s bytes over the span of its messages, and each topic's share of the payload.

    .venv/bin/python bench/log_size.py [--sources mocap camera] [--json]

The mocap run is the baseline: the camera run's MB/min is quoted as a ratio to it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

from aaal_flight.log.reader import iter_messages


def one(source: str, root: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "aaal_flight", "dry-run", "--source", source,
                          "--log-dir", root, "--json"], capture_output=True, text=True,
                         timeout=400)
    try:
        res = json.loads(out.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"source": source, "error": out.stderr[-500:]}
    log = Path(res["log_dir"])
    size = (log / "flight.mcap").stat().st_size
    payload: Counter = Counter()
    t = []
    for m in iter_messages(log):
        payload[m.topic] += len(m.data)
        t.append(m.log_time_ns * 1e-9)
    span = max(t) - min(t)
    total = sum(payload.values())
    return {"source": source, "landed": res.get("landed"), "reason": res.get("reason"),
            "ticks": res.get("ticks"), "span_s": round(span, 1),
            "bytes": size, "mb_per_minute": round(size / span * 60 / 1e6, 3),
            "payload_share": {k: round(v / total, 3) for k, v in payload.most_common(6)}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sources", nargs="+", default=["mocap", "camera"])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        runs = [one(s, d) for s in args.sources]
    out: dict = {"runs": runs}
    ok = {r["source"]: r for r in runs if "mb_per_minute" in r}
    if "mocap" in ok and "camera" in ok:
        out["camera_over_mocap"] = round(ok["camera"]["mb_per_minute"]
                                         / ok["mocap"]["mb_per_minute"], 1)
    if args.json:
        print(json.dumps(out))
    else:
        for r in runs:
            if "error" in r:
                print(f"{r['source']}: dry run failed: {r['error']}")
                continue
            print(f"{r['source']:<7} {r['mb_per_minute']:.2f} MB per flight minute "
                  f"({r['bytes'] / 1e6:.2f} MB over {r['span_s']} s; landed {r['landed']}); "
                  f"payload: " + ", ".join(f"{k} {100 * v:.0f}%"
                                           for k, v in r["payload_share"].items()))
        if "camera_over_mocap" in out:
            print(f"camera / mocap: {out['camera_over_mocap']}×")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
