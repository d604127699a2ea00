#!/usr/bin/env python3
"""Flight log size per flight minute: one mocap and one camera dry run (``aaal dry-run``),
``flight.mcap``'s bytes over the span of its messages, and each topic's share of the payload.

    .venv/bin/python bench/log_size.py [--sources mocap camera] [--camera-formats jpeg png]
                                       [--json]

The mocap run is the baseline: the camera run's MB/min is quoted as a ratio to it. With
``--camera-formats jpeg png`` the camera dry run is flown once per frame format
(``log.camera_format``) and the PNG run's MB/min is quoted against the JPEG run's; the PNG
run's own (lossless) frames are also encoded both ways here, so the per-frame bytes and encode
times compare the very same pixels (``frames``).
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


def one(source: str, root: str, camera_format: str = "jpeg") -> dict:
    out = subprocess.run([sys.executable, "-m", "aaal_flight", "dry-run", "--source", source,
                          "--log-dir", root, "--json", "--set",
                          f"log.camera_format={camera_format}"], capture_output=True, text=True,
                         timeout=400)
    try:
        res = json.loads(out.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"source": source, "camera_format": camera_format, "error": out.stderr[-500:]}
    log = Path(res["log_dir"])
    size = (log / "flight.mcap").stat().st_size
    payload: Counter = Counter()
    t = []
    for m in iter_messages(log):
        payload[m.topic] += len(m.data)
        t.append(m.log_time_ns * 1e-9)
    span = max(t) - min(t)
    total = sum(payload.values())
    return {"source": source, "camera_format": camera_format, "log_dir": str(log),
            "landed": res.get("landed"), "reason": res.get("reason"),
            "ticks": res.get("ticks"), "span_s": round(span, 1),
            "bytes": size, "mb_per_minute": round(size / span * 60 / 1e6, 3),
            "payload_share": {k: round(v / total, 3) for k, v in payload.most_common(6)}}


def encode_both_ways(imgs: list) -> dict:
    """``imgs`` encoded as JPEG q90 (the log's default) and as PNG (OpenCV's default level, as
    the log writes them): mean bytes, median encode ms, PNG over JPEG."""
    import statistics
    import time

    import cv2
    out: dict = {"frames": len(imgs), "shape": list(imgs[0].shape)}
    for fmt, ext, params in (("jpeg", ".jpg", [cv2.IMWRITE_JPEG_QUALITY, 90]),
                             ("png", ".png", [])):
        size, ms = [], []
        for img in imgs:
            t0 = time.perf_counter()
            ok, data = cv2.imencode(ext, img, params)
            ms.append((time.perf_counter() - t0) * 1e3)
            size.append(len(data))
        out[fmt] = {"mean_bytes": round(statistics.fmean(size)),
                    "median_encode_ms": round(statistics.median(ms), 2)}
    out["png_over_jpeg_bytes"] = round(out["png"]["mean_bytes"] / out["jpeg"]["mean_bytes"], 2)
    out["png_over_jpeg_encode"] = round(out["png"]["median_encode_ms"]
                                        / out["jpeg"]["median_encode_ms"], 2)
    return out


def frames_both_ways(log: Path, n: int = 100) -> dict:
    """The lossless frames of a PNG run, and bench/log_writer.py's noisy synthetic arena view
    (a real sensor's noise, which PNG cannot compress away), each encoded both ways."""
    import base64

    import cv2
    import numpy as np
    from log_writer import arena_frame
    imgs = []
    for m in iter_messages(log, ["/camera/image"]):
        d = m.json()
        if d.get("format") == "png":
            imgs.append(cv2.imdecode(np.frombuffer(base64.b64decode(d["data"]), np.uint8),
                                     cv2.IMREAD_UNCHANGED))
    imgs = imgs[:: max(1, len(imgs) // n)][:n]
    if not imgs:
        return {}
    rng = np.random.default_rng(0)
    return {"rendered": encode_both_ways(imgs),
            "noisy_synthetic": encode_both_ways([arena_frame(rng) for _ in range(20)])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sources", nargs="+", default=["mocap", "camera"])
    ap.add_argument("--camera-formats", nargs="+", default=["jpeg"], choices=["jpeg", "png"],
                    help="fly the camera dry run once per frame format (log.camera_format)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        runs = [one(s, d, f) for s in args.sources
                for f in (args.camera_formats if s == "camera" else ["jpeg"])]
        png = next((r for r in runs if r.get("camera_format") == "png" and "log_dir" in r
                    and r["source"] == "camera"), None)
        if png is not None:
            out["frames"] = frames_both_ways(Path(png["log_dir"]))
    out["runs"] = runs
    ok = {(r["source"], r["camera_format"]): r for r in runs if "mb_per_minute" in r}
    if ("mocap", "jpeg") in ok and ("camera", "jpeg") in ok:
        out["camera_over_mocap"] = round(ok["camera", "jpeg"]["mb_per_minute"]
                                         / ok["mocap", "jpeg"]["mb_per_minute"], 1)
    if ("camera", "png") in ok and ("camera", "jpeg") in ok:
        out["camera_png_over_jpeg"] = round(ok["camera", "png"]["mb_per_minute"]
                                            / ok["camera", "jpeg"]["mb_per_minute"], 2)
    if args.json:
        print(json.dumps(out))
    else:
        for r in runs:
            if "error" in r:
                print(f"{r['source']}: dry run failed: {r['error']}")
                continue
            print(f"{r['source']:<7} {r['camera_format'] if r['source'] == 'camera' else '':<5}"
                  f" {r['mb_per_minute']:.2f} MB per flight minute "
                  f"({r['bytes'] / 1e6:.2f} MB over {r['span_s']} s; landed {r['landed']}); "
                  f"payload: " + ", ".join(f"{k} {100 * v:.0f}%"
                                           for k, v in r["payload_share"].items()))
        if "camera_over_mocap" in out:
            print(f"camera / mocap: {out['camera_over_mocap']}×")
        if "camera_png_over_jpeg" in out:
            print(f"camera PNG / JPEG frames: {out['camera_png_over_jpeg']}× per flight minute")
        for name, f in (out.get("frames") or {}).items():
            print(f"{name} frames ({f['frames']}, {f['shape']}) encoded both ways: JPEG q90 "
                  f"{f['jpeg']['mean_bytes']} B ({f['jpeg']['median_encode_ms']} ms), PNG "
                  f"{f['png']['mean_bytes']} B ({f['png']['median_encode_ms']} ms): PNG "
                  f"×{f['png_over_jpeg_bytes']} the bytes, ×{f['png_over_jpeg_encode']} the "
                  "time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
