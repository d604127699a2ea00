"""The flight log's channels served live over Foxglove's WebSocket protocol (``foxglove-sdk``,
the ``live`` extra): Foxglove connects to ``ws://HOST:PORT`` and shows poses, the camera, the
tick row (logic state, supervisor) and events while the flight runs.

Off by default (``[log.live] enabled``). The server binds the configured interface only
(``host``, default loopback: an arena laptop names the companion's arena-network address,
never 0.0.0.0 unless asked). The flight log's writer thread hands each message it writes —
the same topic, schema and JSON bytes — to :meth:`LiveView.publish`, so the control loop pays
nothing more; the SDK sends to subscribed clients from its own threads and drops what a slow
client cannot take. A server that cannot start (port taken, extra not installed) is told and
the flight goes on without it. ``aaal ev-bridge`` serves its status once a second
(``/ev_bridge/status``) the same way, and each mocap pose it forwards to PX4
(:meth:`LiveView.publish_mocap`: the raw sample on ``/mocap/<body>``, ``/<body>/mocap`` as
``foxglove.PoseInFrame``, ``/tf`` ``world`` → ``<body>_mocap`` — the topics and schemas the
app's log gives the follower's own pose when the body is ``follower``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mocap.base.tomlconf import bounds


@dataclass(frozen=True)
class LiveConfig:
    enabled: bool = False
    host: str = "127.0.0.1"  # the interface to bind: loopback unless the arena network is named
    port: int = field(default=8765, metadata=bounds(0, 65535))  # 0: any free port


class LiveView:
    """A Foxglove WebSocket server with one channel per flight-log topic."""

    def __init__(self, cfg: LiveConfig, name: str = "aaal") -> None:
        try:
            import foxglove
        except ImportError:
            from aaal_flight.resources import MissingExtra
            raise MissingExtra("live", "foxglove-sdk") from None
        self._fox = foxglove
        self._ctx = foxglove.Context()  # its own: nothing reaches the SDK's global sinks
        self.server = foxglove.start_server(name=name, host=cfg.host, port=cfg.port,
                                            context=self._ctx)
        self._channels: dict[str, object] = {}
        self.errors = 0  # messages publish_mocap could not serve (counted, never raised)

    @property
    def port(self) -> int:
        return int(self.server.port)

    def publish(self, topic: str, schema_name: str, schema_json: bytes, data: bytes,
                log_time_ns: int) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            schema = self._fox.Schema(name=schema_name, encoding="jsonschema", data=schema_json)
            ch = self._fox.Channel(topic, schema=schema, message_encoding="json",
                                   context=self._ctx)
            self._channels[topic] = ch
        ch.log(data, log_time=log_time_ns)

    def publish_json(self, topic: str, schema_name: str, payload: object,
                     log_time_ns: int) -> None:
        """One JSON message of one of the flight log's schemas (:mod:`aaal_flight.log.schemas`)
        — for a process that serves live without a flight log (``aaal ev-bridge``)."""
        import json

        from aaal_flight.log.encode import jsonable, null
        from aaal_flight.log.schemas import SCHEMAS
        self.publish(topic, schema_name, json.dumps(SCHEMAS[schema_name]).encode(),
                     json.dumps(jsonable(payload, null), default=str).encode(), log_time_ns)

    def publish_mocap(self, msg: object) -> None:
        """One mocap sample (a ``PoseMessage``) as the flight log shows a body's pose: raw on
        ``/mocap/<body>``, ``/<body>/mocap`` (PoseInFrame) and ``/tf`` (``<body>_mocap``), at
        its capture time. Never raises (a bad sample or a failing server is counted)."""
        from aaal_flight.log import schemas
        from aaal_flight.log.encode import finite
        try:
            body, t = msg.body, msg.t_capture_s
            ns = max(0, int(round(t * 1e9)))
            self.publish_json(f"/mocap/{body}", "aaal.MocapSample", schemas.mocap_sample(msg),
                              ns)
            p, q = list(msg.p_enu_m), list(msg.q_wxyz)
            if msg.occluded or not (finite(p) and finite(q)):
                return
            self.publish_json(f"/{body}/mocap", "foxglove.PoseInFrame",
                              schemas.pose_in_frame(t, p, q), ns)
            self.publish_json("/tf", "foxglove.FrameTransform",
                              schemas.frame_transform(t, f"{body}_mocap", p, q), ns)
        except Exception:  # noqa: BLE001 - the live view never stops what it watches
            self.errors += 1

    def close(self) -> None:
        self.server.stop()
