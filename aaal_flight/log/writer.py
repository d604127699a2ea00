"""The flight log: every tick, every decision and every raw input, written as it happens.

A flight directory holds

* ``flight.mcap`` — one MCAP file (the ``mcap`` library) that Foxglove and PlotJuggler open as
  it is. Topics (docs/flight-log.md lists every field):

  - ``/aaal/tick`` (``aaal.Tick``): one row per control tick — the inputs with their times,
    the carrier estimate, the controller's internals in the seed's symbols (q, e_p, e_v, u_v,
    u_a, â_d), its command, what the supervisor let through and why, the PX4 mode;
  - ``/follower/pose``, ``/carrier/estimate`` (``foxglove.PoseInFrame``) and ``/tf``
    (``foxglove.FrameTransform``), drawn from the tick row for Foxglove's 3D panel;
  - ``/aaal/events`` (``aaal.Event``) and ``/aaal/log`` (``foxglove.Log``): mode changes,
    supervisor activations and clears with their reasons, vehicle commands, errors, summary;
  - ``/follower/mocap`` (``foxglove.PoseInFrame``, with ``/tf`` ``follower_mocap``): the
    mocap's pose of the follower itself, logged only (:mod:`aaal_flight.log.own_pose`);
  - raw inputs, so a flight can be re-run (``aaal replay``): ``/mocap/<body>``
    (``aaal.MocapSample``, every sample with its capture and receive times) and
    ``/camera/image`` (``foxglove.CompressedImage``, JPEG or lossless PNG, every
    ``camera_frame_every``-th frame, stamped with its capture time) and ``/camera/detection``
    (``aaal.CameraDetection``: each frame the detector processed, with its inputs);
  - ``/ground/commands`` and ``/ground/telemetry`` (``aaal.Record``): the ground-link
    traffic — each accepted operator command, each telemetry sample sent to the console;
  - ``/px4/clock`` (``aaal.VehicleClock``): PX4's boot-time offset (local − boot) as
    :class:`~aaal_flight.edges.vehicle_clock.VehicleClock` estimates it, so the log lines up
    with the vehicle's ``.ulg`` (``aaal report --ulog``).

  Message ``log_time`` is the app's monotonic clock (ns); a raw input's is its capture time.
* ``meta.json`` — the configuration and versions, written (and fsynced) first.

What survives what. The control loop only puts copies of its messages on a queue; a writer
thread of its own opens the files (``meta.json`` and the directory fsynced first), encodes the
messages (JPEG too), writes them in small chunks and closes the chunk in progress every
``flush_period_s`` (50 ms), handing it to the OS: a Ctrl-C, a crash or a SIGKILL of the app
loses at most that last period. An ``fsync`` every ``fsync_period_s``, in the same thread (on an
SD card an fsync can block for hundreds of milliseconds: never in the control loop), bounds
what a power cut can take. A file cut mid-chunk (no footer, a half-written record) reads back
to its last whole chunk (:mod:`aaal_flight.log.reader`) and ``aaal log recover`` rewrites it as
a valid MCAP. A disk that fails (full, unplugged) makes the writer thread mark the log failed
and count what is lost — a failing fsync (EIO) too, which before was swallowed; nothing ever
raises into the control loop — the flight goes on, the app
tells the operator over the ground link and puts :attr:`FlightLog.failed` in the flight's
result. A field that JSON cannot hold is written as its ``str()``; it never stops the log.
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from aaal_flight.log import schemas
from aaal_flight.log.encode import (  # noqa: F401 - flatten, new_flight_dir: the log's API
    Counted,
    finite,
    flatten,
    jsonable,
    new_flight_dir,
    null,
)
from aaal_flight.log.reader import read_events, read_ticks  # noqa: F401 - the log's API

FLIGHT = "flight.mcap"
META = "meta.json"
TICK_TOPIC, EVENT_TOPIC, LOG_TOPIC = "/aaal/tick", "/aaal/events", "/aaal/log"
FOLLOWER_TOPIC, CARRIER_TOPIC, TF_TOPIC = "/follower/pose", "/carrier/estimate", "/tf"
CAMERA_TOPIC, CLOCK_TOPIC, MOCAP_PREFIX = "/camera/image", "/px4/clock", "/mocap/"
DETECTION_TOPIC = "/camera/detection"  # each frame the detector processed (exact re-detection)
CAMERA_FORMATS = {"jpeg": ".jpg", "png": ".png"}
GROUND_COMMAND_TOPIC, GROUND_TELEMETRY_TOPIC = "/ground/commands", "/ground/telemetry"
# the follower's own mocap pose (aaal_flight/log/own_pose.py), and its /tf child frame
FOLLOWER_MOCAP_TOPIC, FOLLOWER_MOCAP_FRAME = "/follower/mocap", "follower_mocap"

_STOP = object()
_WARN_KINDS = {"supervisor", "offboard_lost", "touchdown_timeout", "signal", "log_failed",
               "shutdown_land"}
_ERROR_KINDS = {"error", "crash", "kill", "land", "aborted_before_flight"}


class FlightLog:
    """Incremental writer of one flight directory. Never raises from its recording methods;
    the control loop only queues (:data:`queue_max` items at most, beyond: dropped, counted)."""

    def __init__(self, directory: str | Path, meta: Mapping[str, Any] | None = None,
                 fsync_period_s: float = 1.0, clock: Callable[[], float] = time.monotonic, *,
                 flush_period_s: float = 0.05, chunk_size_bytes: int = 64 * 1024,
                 camera_frame_every: int = 1, jpeg_quality: int = 90,
                 camera_format: str = "jpeg",
                 queue_max: int = 20000, fsync: Callable[[int], None] = os.fsync,
                 live: Any = None) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self._fsync = fsync  # os.fsync (a test may pass one that fails, as a dying SD card does)
        self.fsync_period_s = fsync_period_s
        self.flush_period_s = flush_period_s
        self._chunk_size = chunk_size_bytes
        self.camera_frame_every = max(1, int(camera_frame_every))
        self.jpeg_quality = int(jpeg_quality)
        if camera_format not in CAMERA_FORMATS:
            raise ValueError(f"camera_format: {camera_format!r}, expected one of "
                             f"{sorted(CAMERA_FORMATS)}")
        self.camera_format = camera_format  # png: lossless, what exact re-detection needs
        self.failed: str | None = None  # why writing stopped, if it did
        self.rows = 0  # tick rows handed to the OS
        self.lost_rows = 0  # tick rows that never reached the file
        self.dropped: dict[str, int] = {}  # messages of other kinds lost, by kind
        self.fsyncs = 0
        self._frames_seen = 0
        self._last_clock: tuple[float, float, int] | None = None
        self._pending_rows = 0  # tick rows in the chunk in progress
        self._pending_msgs = 0  # messages of any kind in it
        self.messages = 0  # messages handed to the OS
        self._q: queue.Queue = queue.Queue(maxsize=queue_max)
        self._first_row_keys: list[str] | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._schema_json: dict[str, bytes] = {}
        self._meta = jsonable(dict(meta or {}))
        # a LiveView (aaal_flight/log/live.py): each message written is also served live
        self._live = live
        self.live_errors = 0
        self._writer: Writer | None = None
        self._file = None
        # the files are opened by the writer thread too: an open can block on a stalled card
        self._thread = threading.Thread(target=self._run, name="flight-log-writer", daemon=True)
        self._thread.start()

    def _open(self) -> None:
        with (self.dir / META).open("w") as fh:
            fh.write(json.dumps(self._meta, indent=1))
            fh.flush()
            self._fsync(fh.fileno())
        self._file = Counted(open(self.dir / FLIGHT, "wb"))  # noqa: SIM115 - closed by _finish
        self._writer = Writer(self._file, chunk_size=self._chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="aaal")
        self._writer.add_metadata("aaal", {"meta_json": json.dumps(self._meta, default=str)})
        # the directory entries of the new files are only durable once the directory is synced
        fd = os.open(self.dir, os.O_RDONLY)
        try:
            self._fsync(fd)
        finally:
            os.close(fd)

    @property
    def path(self) -> Path:
        return self.dir / FLIGHT

    # -- what the flight records (control loop / event loop: queue only) ------------------
    def tick(self, row: Mapping[str, Any]) -> None:
        """One control tick; the first row fixes the fields (later extra keys are dropped)."""
        # a copy: a later change to the caller's dict must not leak into the log
        self._put(("tick", float(row.get("t_s", self._clock())), dict(row)))

    def event(self, kind: str, t_s: float, **fields: Any) -> None:
        """One event ``{"t_s", "kind", ...}`` (also a ``foxglove.Log`` line)."""
        try:  # encoded now, so later changes to the caller's data do not leak in
            ev = json.loads(json.dumps(jsonable({"t_s": t_s, "kind": kind, **fields}),
                                       default=str))
        except (TypeError, ValueError) as exc:  # e.g. a circular structure: say so, go on
            ev = {"t_s": t_s, "kind": kind, "unencodable": str(exc)}
        self._put(("event", t_s, ev))

    def record(self, topic: str, t_s: float, payload: Mapping[str, Any],
               schema: str = "aaal.Record", copy: bool = False) -> None:
        """Any JSON record on ``topic`` (e.g. the replay's tick inputs). Not copied unless
        ``copy``: the caller hands over a payload it builds fresh and does not change again."""
        if copy:
            payload = jsonable(payload, null)
        self._put(("record", t_s, (topic, schema, payload)))

    def mocap_sample(self, msg: Any) -> None:
        """One raw mocap sample (a :class:`mocap.streams.schema.PoseMessage`)."""
        self._put(("mocap", msg.t_capture_s, msg))

    def own_pose(self, msg: Any) -> None:
        """One accepted mocap sample of the follower's own body (a ``PoseMessage``): kept as a
        raw sample and as ``/follower/mocap`` + ``/tf``; never fed to the control loop."""
        self._put(("own", msg.t_capture_s, msg))

    def camera_frame(self, t_capture_s: float, seq: int, image: np.ndarray) -> None:
        """One raw camera frame (encoded as JPEG or PNG in the writer thread)."""
        self._frames_seen += 1
        if (self._frames_seen - 1) % self.camera_frame_every == 0:
            self._put(("frame", t_capture_s, (seq, image)))

    def camera_detection(self, t_capture_s: float, seq: int, q_hint_wxyz: Any,
                         detected: bool, state: Any, t_done_s: float) -> None:
        """One frame the camera source's detector processed, in processing order: the
        attitude it was given (``q_hint_wxyz``), whether it found the pad, the follower state
        that placed it (a ``FollowerState`` or None) and when it was done. With the frames
        kept losslessly this is all ``aaal replay --set camera.…`` needs to detect them again
        exactly (:mod:`aaal_flight.log.redetect`). Floats as JSON's round-trip repr."""
        st = None if state is None else {
            "t_s": state.t_s, "p_enu_m": state.p_enu_m, "q_wxyz": state.q_wxyz}
        self._put(("record", t_capture_s, (DETECTION_TOPIC, "aaal.CameraDetection", jsonable({
            "t_capture_s": t_capture_s, "seq": int(seq), "q_hint_wxyz": q_hint_wxyz,
            "detected": bool(detected), "state": st, "t_done_s": t_done_s}, str))))

    def vehicle_clock(self, t_s: float, offset_s: float | None, resets: int = 0) -> None:
        """PX4's boot-time offset (local − boot, s) at ``t_s``: written when it moves by 10 µs
        or more, and once a second (call it every tick)."""
        if offset_s is None:
            return
        last = self._last_clock
        if last is None or abs(offset_s - last[1]) >= 1e-5 or t_s - last[0] >= 1.0 \
                or resets != last[2]:
            self._last_clock = (t_s, offset_s, resets)
            self._put(("record", t_s, (CLOCK_TOPIC, "aaal.VehicleClock",
                                       {"t_s": t_s, "offset_s": offset_s, "resets": resets})))

    def _put(self, item: tuple) -> None:
        if self.failed:
            self._lose(item)
            return
        try:
            self._q.put_nowait(item)
        except queue.Full:
            self._lose(item)

    def _lose(self, item: Any) -> None:
        if isinstance(item, tuple) and item[0] == "tick":
            self.lost_rows += 1
        elif isinstance(item, tuple):
            self.dropped[item[0]] = self.dropped.get(item[0], 0) + 1

    # -- the writer thread ------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._open()
        except OSError as exc:
            self._fail(exc)
        t_flush = t_sync = time.monotonic()
        while True:
            try:
                item = self._q.get(timeout=self.flush_period_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                self._q.task_done()
                break
            try:
                if self.failed:
                    if item is not None:
                        self._lose(item)
                    continue
                if item is not None:
                    self._write(item)
                now = time.monotonic()
                if now - t_flush >= self.flush_period_s:
                    self._flush()
                    t_flush = now
                if now - t_sync >= self.fsync_period_s:
                    # a failing fsync is the disk failing (before, it was swallowed): say so
                    self._fsync(self._file.fileno())
                    self.fsyncs += 1
                    t_sync = now
            except (OSError, ValueError) as exc:
                self._fail(exc)
            finally:
                if item is not None:
                    self._q.task_done()
        self._finish()

    def _flush(self) -> None:
        self._writer.flush()  # closes the chunk in progress and hands it to the OS
        self.rows += self._pending_rows
        self.messages += self._pending_msgs
        self._pending_rows = self._pending_msgs = 0

    @property
    def idle(self) -> bool:
        """Everything recorded so far has been handed to the OS (or lost: see ``failed``)."""
        return self.failed is not None or not self._thread.is_alive() or (
            self._q.unfinished_tasks == 0 and self._pending_msgs == 0)

    def wait_written(self, timeout_s: float = 5.0) -> bool:
        """Block until everything recorded so far is handed to the OS, or lost because the
        log failed (True), or ``timeout_s`` passed (False). For tests and the shutdown."""
        deadline = time.monotonic() + timeout_s
        while not self.idle:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def _fail(self, exc: BaseException) -> None:
        self.failed = f"{type(exc).__name__}: {exc}"
        self.lost_rows += self._pending_rows
        self._pending_rows = self._pending_msgs = 0

    def _channel(self, topic: str, schema: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema)
            if sid is None:
                self._schema_json[schema] = json.dumps(schemas.SCHEMAS[schema]).encode()
                sid = self._writer.register_schema(schema, "jsonschema",
                                                   self._schema_json[schema])
                self._schemas[schema] = sid
            cid = self._writer.register_channel(topic, "json", sid)
            self._channels[topic] = cid
        return cid

    def _emit(self, topic: str, schema: str, t_s: float, payload: Any) -> None:
        data = json.dumps(payload, default=str, allow_nan=False).encode()
        ns = max(0, int(round(t_s * 1e9)))
        self._writer.add_message(self._channel(topic, schema), log_time=ns, data=data,
                                 publish_time=ns)
        self._pending_msgs += 1
        if self._live is not None:
            try:
                self._live.publish(topic, schema, self._schema_json[schema], data, ns)
            except Exception:  # noqa: BLE001 - the live view never stops the log
                self.live_errors += 1

    def _write(self, item: tuple) -> None:
        kind, t_s, body = item
        if kind == "tick":
            self._write_tick(t_s, body)
        elif kind == "event":
            ev = jsonable(body)
            self._emit(EVENT_TOPIC, "aaal.Event", t_s, ev)
            k = str(body.get("kind"))
            level = (schemas.LOG_ERROR if k in _ERROR_KINDS else
                     schemas.LOG_WARNING if k in _WARN_KINDS else schemas.LOG_INFO)
            self._emit(LOG_TOPIC, "foxglove.Log", t_s,
                       schemas.log_entry(t_s, k, str(body.get("text", k)), level))
        elif kind == "record":
            topic, schema, payload = body
            self._emit(topic, schema, t_s, jsonable(payload, null))
        elif kind in ("mocap", "own"):
            m = body
            self._emit(MOCAP_PREFIX + m.body, "aaal.MocapSample", t_s,
                       jsonable(schemas.mocap_sample(m), null))
            p, q = list(m.p_enu_m), list(m.q_wxyz)
            if kind == "own" and not m.occluded and finite(p) and finite(q):
                self._emit(FOLLOWER_MOCAP_TOPIC, "foxglove.PoseInFrame", t_s,
                           schemas.pose_in_frame(t_s, p, q))
                self._emit(TF_TOPIC, "foxglove.FrameTransform", t_s,
                           schemas.frame_transform(t_s, FOLLOWER_MOCAP_FRAME, p, q))
        elif kind == "frame":
            import cv2
            seq, image = body
            params = ([cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality]
                      if self.camera_format == "jpeg" else [])  # png: OpenCV's default level
            ok, data = cv2.imencode(CAMERA_FORMATS[self.camera_format], image, params)
            if not ok:
                self._lose(item)
                return
            msg = schemas.compressed_image(t_s, data.tobytes(), fmt=self.camera_format)
            msg["seq"] = int(seq)  # beyond the schema: the capture's own counter, for replay
            self._emit(CAMERA_TOPIC, "foxglove.CompressedImage", t_s, msg)

    def _write_tick(self, t_s: float, row: Mapping[str, Any]) -> None:
        if self._first_row_keys is None:
            self._first_row_keys = list(row)
        clean = jsonable({k: row.get(k) for k in self._first_row_keys}, null)
        self._emit(TICK_TOPIC, "aaal.Tick", t_s, clean)
        self._pending_rows += 1
        p_f = [row.get(f"p_f_{a}") for a in "xyz"]
        q_f = [row.get(f"q_f_{a}") for a in "wxyz"]
        if finite(p_f) and finite(q_f):
            self._emit(FOLLOWER_TOPIC, "foxglove.PoseInFrame", t_s,
                       schemas.pose_in_frame(t_s, p_f, q_f))
            self._emit(TF_TOPIC, "foxglove.FrameTransform", t_s,
                       schemas.frame_transform(t_s, "follower", p_f, q_f))
        p_t = [row.get(f"p_t_{a}") for a in "xyz"]
        if finite(p_t):
            self._emit(CARRIER_TOPIC, "foxglove.PoseInFrame", t_s,
                       schemas.pose_in_frame(t_s, p_t, (1.0, 0.0, 0.0, 0.0)))
            self._emit(TF_TOPIC, "foxglove.FrameTransform", t_s,
                       schemas.frame_transform(t_s, "carrier_estimate", p_t, (1.0, 0, 0, 0)))

    def _finish(self) -> None:
        try:
            if not self.failed and self._writer is not None:
                self._writer.finish()  # the summary and footer: a complete, indexed file
                self._file.flush()
                self.rows += self._pending_rows
                self.messages += self._pending_msgs
                self._pending_rows = self._pending_msgs = 0
                self._fsync(self._file.fileno())
                self.fsyncs += 1
        except (OSError, ValueError) as exc:
            self._fail(exc)
        try:
            if self._file is not None:
                self._file.close()
        except OSError:
            pass

    def close(self) -> None:
        """Write what is queued, the MCAP summary and footer, fsync, close. Idempotent."""
        if not self._thread.is_alive():
            return
        while True:
            try:
                self._q.put(_STOP, timeout=1.0)
                break
            except queue.Full:
                if not self._thread.is_alive():
                    return
        self._thread.join(timeout=30.0)

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
