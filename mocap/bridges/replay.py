"""Record a pose stream to JSON lines and replay it onto Zenoh with its original timing.

    python -m mocap.bridges.replay record run.jsonl [--seconds 30] [--set zenoh.connect=[...]]
    python -m mocap.bridges.replay play run.jsonl [--speed 1.0] [--set ...]

A recording holds one :func:`mocap.streams.schema.to_json` line per accepted sample, in arrival
order.
Replay publishes a bridge status (``<prefix>/_bridges/replay/status``) like every bridge.
Replay re-bases capture times onto the local clock (``t_new = t_start + (t − t_first) /
speed``) and publishes each body under a fresh publisher id, so a replay is never confused
with the live publisher it was recorded from.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO

from mocap.base.tomlconf import ConfigError, load
from mocap.bridges.status import StatusBook, StatusPublisher, StatusTicker
from mocap.streams.schema import MocapDecodeError, PoseMessage, from_json, to_json
from mocap.streams.zenoh_io import PosePublisher, PoseSubscriber, ZenohConfig, open_session


class Recorder:
    """Writes every sample a :class:`PoseSubscriber` accepts as one JSON line (thread-safe)."""

    def __init__(self, out: IO[str]) -> None:
        self._out = out
        self._lock = threading.Lock()
        self.count = 0

    def __call__(self, msg: PoseMessage) -> None:
        line = to_json(msg)
        with self._lock:
            self._out.write(line + "\n")
            self.count += 1


def read_recording(lines: Iterable[str]) -> Iterator[PoseMessage]:
    """Messages of a recording; a bad line raises :class:`MocapDecodeError` with its number."""
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            yield from_json(line)
        except MocapDecodeError as exc:
            raise MocapDecodeError(f"line {i}: {exc}") from None


def rebase(msgs: Iterable[PoseMessage], t_start_s: float, speed: float = 1.0
           ) -> Iterator[PoseMessage]:
    """Shift capture times so the first sample is at ``t_start_s``, scaled by ``1/speed``."""
    if speed <= 0:
        raise ValueError(f"speed {speed!r} must be > 0")
    t0: float | None = None
    for m in msgs:
        if t0 is None:
            t0 = m.t_capture_s
        yield replace(m, t_capture_s=t_start_s + (m.t_capture_s - t0) / speed,
                      t_receive_s=None)


def play(msgs: Iterable[PoseMessage], publish: Callable[[PoseMessage], None], *,
         speed: float = 1.0, clock: Callable[[], float] = time.monotonic,
         sleep: Callable[[float], None] = time.sleep) -> int:
    """Publish ``msgs`` when their re-based capture time comes; return the count published."""
    n = 0
    for m in rebase(msgs, clock(), speed):
        wait = m.t_capture_s - clock()
        if wait > 0:
            sleep(wait)
        publish(m)
        n += 1
    return n


@dataclass(frozen=True)
class ReplayConfig:
    """``[zenoh]`` session of the recorder/player."""

    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mocap.bridges.replay",
                                 description="Record or replay a mocap pose stream.")
    ap.add_argument("action", choices=["record", "play"])
    ap.add_argument("file", type=Path, help="JSON-lines recording")
    ap.add_argument("--config", help="TOML file with a [zenoh] table")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. zenoh.multicast_scouting=false")
    ap.add_argument("--seconds", type=float, default=None, help="record: stop after this long")
    ap.add_argument("--speed", type=float, default=1.0, help="play: time scale (2 = twice as fast)")
    ap.add_argument("--match-timeout-s", type=float, default=3.0,
                    help="play: wait this long at most for a subscriber before starting")
    ap.add_argument("--json", action="store_true", help="print the count as JSON")
    a = ap.parse_args(argv)
    try:
        cfg = load(ReplayConfig, a.config, a.set)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    session = open_session(cfg.zenoh)
    try:
        if a.action == "record":
            with a.file.open("w") as out:
                rec = Recorder(out)
                sub = PoseSubscriber(session, keys=cfg.zenoh.keys, on_accept=rec)
                try:
                    time.sleep(a.seconds if a.seconds is not None else 1e9)
                except KeyboardInterrupt:
                    pass
                sub.close()
                n = rec.count
        else:
            try:
                with a.file.open() as fh:
                    msgs = list(read_recording(fh))
            except (OSError, MocapDecodeError) as exc:
                print(f"error: {a.file}: {exc}", file=sys.stderr)
                return 2
            pubs = {b: PosePublisher(session, b, keys=cfg.zenoh.keys)
                    for b in dict.fromkeys(m.body for m in msgs)}
            # Start once someone listens (bounded), so the head of the recording is not lost.
            deadline = time.monotonic() + a.match_timeout_s
            while not all(p.matched for p in pubs.values()) and time.monotonic() < deadline:
                time.sleep(0.01)
            # The replay shows in aaal mocap-status like any bridge (kind "replay").
            book = StatusBook("replay", "replay")
            book.set_state("streaming", str(a.file))
            ticker = StatusTicker(book, StatusPublisher(session, "replay", cfg.zenoh.keys), 1.0)

            def publish(m: PoseMessage) -> None:
                out = pubs[m.body].publish_message(m)
                now = time.monotonic()
                book.published(out.body, out.publisher_id, out.t_capture_s, now,
                               occluded=out.occluded)
                ticker.tick(now)

            n = play(msgs, publish, speed=a.speed)
            book.set_state("done", str(a.file))
            ticker.final(time.monotonic())
            time.sleep(0.05)  # let the last express puts leave
    finally:
        session.close()
    print(json.dumps({"action": a.action, "samples": n}) if a.json else f"{a.action}: {n} samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
