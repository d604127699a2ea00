"""The MAVLink relay on real loopback UDP, the carrier drag rewrite, and the log check."""

from __future__ import annotations

import asyncio
import socket
import time

from pymavlink.dialects.v20 import common as mavlink

from aaal_flight.harness.faults.catalogue import FaultSpec, RowResult
from aaal_flight.harness.faults.injectors import CarrierDrag
from aaal_flight.harness.faults.judge import check_log, judge
from aaal_flight.harness.faults.relay import MavlinkRelay, VehicleView
from aaal_flight.log.writer import FLIGHT, FlightLog
from mocap.base.ports import free_udp_port

LAND = (4 << 16) | (6 << 24)
OFFBOARD = 6 << 16


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


async def _recv(sock: socket.socket, timeout: float = 1.0) -> bytes | None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            return sock.recv(4096)
        except BlockingIOError:
            await asyncio.sleep(0.005)
    return None


async def test_that_the_relay_forwards_observes_and_drops():
    stub, app = _udp(), _udp()
    relay_port = free_udp_port()
    relay = MavlinkRelay(relay_port, app.getsockname()[1])
    await relay.start()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    try:
        hb = mav.heartbeat_encode(2, 12, 1 | 128, OFFBOARD, 4).pack(mav)
        stub.sendto(hb, ("127.0.0.1", relay_port))
        got = await _recv(app)
        assert got == hb
        assert relay.view.mode == "OFFBOARD" and relay.view.armed
        # the app answers to the relay's socket; the relay sends it on to the stub
        sp = gcs.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(gcs)
        app.sendto(sp, ("127.0.0.1", relay._app_side.transport.get_extra_info("sockname")[1]))
        assert await _recv(stub) == sp
        # offboard refused: setpoints dropped, commands still pass
        relay.drop_setpoints = True
        cmd = gcs.command_long_encode(1, 1, 176, 0, 129, 6, 0, 0, 0, 0, 0).pack(gcs)
        addr = ("127.0.0.1", relay._app_side.transport.get_extra_info("sockname")[1])
        app.sendto(sp, addr)
        app.sendto(cmd, addr)
        assert await _recv(stub) == cmd
        assert await _recv(stub, 0.2) is None
        # link loss: nothing passes either way, but the relay still sees PX4 land
        relay.drop_all = True
        stub.sendto(mav.heartbeat_encode(2, 12, 1 | 128, LAND, 4).pack(mav),
                    ("127.0.0.1", relay_port))
        assert await _recv(app, 0.2) is None
        assert relay.view.mode == "LAND"
        assert [c for _, c in relay.view.changes] == ["px4:OFFBOARD", "px4:armed", "px4:LAND"]
        # a GCS mode switch goes to the stub even so (a second ground station)
        relay.send_mode_hold()
        m = mavlink.MAVLink(None).parse_buffer(await _recv(stub))[0]
        assert m.get_type() == "COMMAND_LONG" and m.command == 176 and m.param3 == 3
    finally:
        relay.close()
        stub.close()
        app.close()


def test_that_the_carrier_drag_moves_position_setpoints_after_activation():
    drag = CarrierDrag((1.0, 0.0), speed_m_s=1.0)
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    raw = mav.set_position_target_local_ned_encode(0, 2, 1, 1, 0, 1.0, 2.0, -1.0, 0, 0, 0,
                                                   0, 0, 0, 0, 0).pack(mav)
    msg = mavlink.MAVLink(None).parse_buffer(raw)[0]
    assert drag(msg) is None  # not active: unchanged
    drag.t_active = time.monotonic() - 2.0
    t_before = time.monotonic()
    out = mavlink.MAVLink(None).parse_buffer(drag(msg))[0]
    t_after = time.monotonic()
    assert out.x == 1.0  # north unchanged
    # east + 1 m/s × the time since activation, read between the two clock readings
    lo, hi = 2.0 + (t_before - drag.t_active), 2.0 + (t_after - drag.t_active)
    assert lo - 1e-3 <= out.y <= hi + 1e-3, (lo, out.y, hi)
    assert out.vy == 1.0
    assert out.get_srcSystem() == 245


def _write_log(d, events, ticks, cut_last=False):
    with FlightLog(d) as log:
        for t in ticks:
            log.tick({"t_s": t, "q": 0})
        for e in events:
            log.event(e["kind"], e["t_s"])
    if cut_last:  # a kill: the footer never written
        data = (d / FLIGHT).read_bytes()
        (d / FLIGHT).write_bytes(data[:-10])


def test_that_the_log_check_wants_a_summary_and_ticks_to_the_end(tmp_path):
    ev = [{"t_s": 1.0, "kind": "offboard"}, {"t_s": 3.0, "kind": "land"},
          {"t_s": 3.1, "kind": "summary"}]
    _write_log(tmp_path / "ok", ev, [1.0 + 0.01 * i for i in range(201)])
    assert check_log(str(tmp_path / "ok"), killed=False) == []
    _write_log(tmp_path / "nosum", ev[:-1], [1.0 + 0.01 * i for i in range(201)])
    assert any("summary" in p for p in check_log(str(tmp_path / "nosum"), killed=False))
    _write_log(tmp_path / "short", ev, [1.0, 1.5])
    assert any("ticks end" in p for p in check_log(str(tmp_path / "short"), killed=False))


def test_that_a_killed_app_log_may_lose_only_a_cut_last_line(tmp_path):
    ev = [{"t_s": 1.0, "kind": "offboard"}, {"t_s": 2.0, "kind": "supervisor"}]
    _write_log(tmp_path / "k", ev, [1.0 + 0.01 * i for i in range(100)], cut_last=True)
    assert check_log(str(tmp_path / "k"), killed=True, t_kill_s=2.0) == []
    assert any("before the kill" in p
               for p in check_log(str(tmp_path / "k"), killed=True, t_kill_s=3.0))
    # the app that ended by itself closed its log: a cut file is a problem then
    assert any("cut short" in p for p in check_log(str(tmp_path / "k"), killed=False))


def test_that_a_kill_right_at_offboard_entry_may_leave_no_ticks(tmp_path):
    # CI's sigkill-q0 row: the kill came on the first tick, inside the writer's flush period
    ev = [{"t_s": 1.0, "kind": "offboard"}]
    _write_log(tmp_path / "k", ev, [], cut_last=True)
    assert check_log(str(tmp_path / "k"), killed=True, t_kill_s=1.03) == []
    # ... but not a kill long after offboard started with nothing logged in between
    assert any("no ticks logged" in p and "before the kill" in p
               for p in check_log(str(tmp_path / "k"), killed=True, t_kill_s=2.0))
    assert any("no ticks logged" in p for p in check_log(str(tmp_path / "k"), killed=False))


def test_that_a_px4_reaction_late_by_what_the_stub_dropped_is_allowed_and_no_more(tmp_path):
    ev = [{"t_s": 1.0, "kind": "offboard"}, {"t_s": 3.0, "kind": "land"},
          {"t_s": 3.1, "kind": "summary"}]
    _write_log(tmp_path, ev, [1.0 + 0.01 * i for i in range(201)])
    spec = FaultSpec("link_loss", "t", "HOLD", ("px4:HOLD",), 0.75)

    def row(dropped_s: float, t_hold: float) -> RowResult:
        res = RowResult("link_loss", 1, "HOLD", 0.75, log_dir=str(tmp_path))
        view = VehicleView(mode="HOLD", armed=True, landed_state=2,
                           changes=[(2.0 + t_hold, "px4:HOLD")])
        judge(spec, res, view, 2.0, {}, killed=False, stub_final={"dropped_s": dropped_s})
        return res

    assert row(0.0, 0.7).passed
    late = row(0.0, 0.9)  # 0.15 s past the bound on a stub that dropped nothing: a failure
    assert not late.passed and any("> bound 0.75 s" in p for p in late.problems)
    starved = row(0.2, 0.9)  # the stub dropped 0.2 s: PX4's clock ran that much behind
    assert starved.passed and starved.stub_dropped_s == 0.2, starved.problems
    assert not row(0.1, 0.9).passed
