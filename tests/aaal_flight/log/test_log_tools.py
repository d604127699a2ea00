"""aaal log export --csv / recover / info, and the raw inputs (mocap, camera, PX4 clock) that
the flight log keeps with their own schemas."""

import csv
import json
import subprocess
import sys

import cv2
import numpy as np
from mcap.reader import make_reader

from aaal_flight.log.reader import iter_messages
from aaal_flight.log.schemas import stamp_s
from aaal_flight.log.writer import FLIGHT, FlightLog
from mocap.streams.schema import PoseMessage


def _flight(d, frames=3):
    with FlightLog(d, meta={"config": {"x": 1}}) as log:
        for k in range(50):
            t = 10.0 + 0.01 * k
            log.tick({"t_s": t, "q": 0, "p_f_x": 1.0, "p_f_y": 2.0, "p_f_z": 3.0,
                      "q_f_w": 1.0, "q_f_x": 0.0, "q_f_y": 0.0, "q_f_z": 0.0,
                      "p_t_x": 0.0, "p_t_y": 0.0, "p_t_z": 0.5, "action": "NONE"})
            log.vehicle_clock(t, 1234.5 + 1e-6 * k)
            log.mocap_sample(PoseMessage(body="carrier", t_capture_s=t - 0.004,
                                         p_enu_m=(0.0, 0.0, 0.5), q_wxyz=(1.0, 0, 0, 0),
                                         seq=k, t_receive_s=t - 0.001))
        img = np.zeros((48, 64, 3), np.uint8)
        img[10:20, 10:30] = 255
        for k in range(frames):
            log.camera_frame(10.0 + 0.033 * k, k, img)
        log.event("landed", 10.5, text="landed on the pad")


def _aaal(*args):
    return subprocess.run([sys.executable, "-m", "aaal_flight", *args], capture_output=True,
                          text=True, timeout=120)


def test_that_raw_inputs_are_kept_with_their_capture_times_and_foxglove_schemas(tmp_path):
    _flight(tmp_path / "f")
    by_topic: dict[str, list] = {}
    with (tmp_path / "f" / FLIGHT).open("rb") as fh:
        for schema, ch, msg in make_reader(fh).iter_messages():
            by_topic.setdefault(ch.topic, []).append((schema.name, msg, json.loads(msg.data)))
    mocap = by_topic["/mocap/carrier"]
    assert len(mocap) == 50 and mocap[7][2]["seq"] == 7
    assert abs(mocap[7][2]["t_capture_s"] - (10.07 - 0.004)) < 1e-12
    assert abs(mocap[7][1].log_time - round((10.07 - 0.004) * 1e9)) <= 1
    name, _, img = by_topic["/camera/image"][2]
    assert name == "foxglove.CompressedImage" and img["format"] == "jpeg"
    assert abs(stamp_s(img["timestamp"]) - 10.066) < 1e-9
    import base64
    back = cv2.imdecode(np.frombuffer(base64.b64decode(img["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert back.shape == (48, 64, 3) and back[15, 20].mean() > 200
    name, _, pose = by_topic["/follower/pose"][0]
    assert name == "foxglove.PoseInFrame" and pose["frame_id"] == "world"
    assert pose["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 3.0}
    assert pose["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    assert {m[2]["child_frame_id"] for m in by_topic["/tf"]} == {"follower", "carrier_estimate"}
    # the offset moves by 1 µs a tick: written once when it starts, then on a 10 µs move
    clock = [m[2]["offset_s"] for m in by_topic["/px4/clock"]]
    assert 1 < len(clock) < 50 and abs(clock[0] - 1234.5) < 1e-12
    assert by_topic["/aaal/log"][0][2]["message"] == "landed on the pad"


def test_that_camera_frames_can_be_thinned(tmp_path):
    with FlightLog(tmp_path / "f", camera_frame_every=3) as log:
        for k in range(10):
            log.camera_frame(0.1 * k, k, np.zeros((8, 8), np.uint8))
    seqs = [m.json()["seq"] for m in iter_messages(tmp_path / "f", ["/camera/image"])]
    assert seqs == [0, 3, 6, 9]


def test_that_png_frames_read_back_pixel_for_pixel_and_jpeg_ones_do_not(tmp_path):
    import base64

    from aaal_flight.log.redetect import _decode
    rng = np.random.default_rng(1)
    colour = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    grey = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    for fmt in ("png", "jpeg"):
        with FlightLog(tmp_path / fmt, camera_format=fmt) as log:
            log.camera_frame(1.0, 0, colour)
            log.camera_frame(1.1, 1, grey)
        imgs = [m.json() for m in iter_messages(tmp_path / fmt, ["/camera/image"])]
        assert [i["format"] for i in imgs] == [fmt, fmt]
        back = [_decode(i) for i in imgs]
        assert back[0].shape == colour.shape and back[1].shape == grey.shape
        same = np.array_equal(back[0], colour) and np.array_equal(back[1], grey)
        assert same == (fmt == "png")
        assert base64.b64decode(imgs[0]["data"])[:4] == (b"\x89PNG" if fmt == "png"
                                                          else b"\xff\xd8\xff\xe0")
    import pytest
    with pytest.raises(ValueError, match="camera_format"):
        FlightLog(tmp_path / "bad", camera_format="bmp")


def test_that_the_csv_export_opens_as_one_time_column_per_file(tmp_path):
    _flight(tmp_path / "f")
    out = _aaal("log", "export", str(tmp_path / "f"), "--csv", "--json")
    assert out.returncode == 0, out.stderr
    written = json.loads(out.stdout)
    with open(tmp_path / "f" / "csv" / "ticks.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 50 and rows[0]["t_s"] == "10.0" and rows[3]["p_f_y"] == "2.0"
    with open(tmp_path / "f" / "csv" / "mocap_carrier.csv", newline="") as fh:
        m = list(csv.DictReader(fh))
    assert len(m) == 50 and {"t_s", "p_enu_m_x", "q_wxyz_w", "seq"} <= set(m[0])
    assert written[str(tmp_path / "f" / "csv" / "events.csv")] == 1
    assert not any("image" in p for p in written)  # images are not CSV


def test_that_recover_makes_a_cut_log_valid_and_info_says_it_was_cut(tmp_path):
    d = tmp_path / "f"
    _flight(d, frames=40)
    data = (d / FLIGHT).read_bytes()
    (d / FLIGHT).write_bytes(data[: int(len(data) * 0.8)])
    info = json.loads(_aaal("log", "info", str(d), "--json").stdout)
    assert info["cut"] is not None and info["topics"]["/aaal/tick"]["messages"] == 50
    out = _aaal("log", "recover", str(d), "--json")
    assert out.returncode == 0, out.stderr
    rec = json.loads(out.stdout)
    assert rec["cut"] is not None and rec["messages"] > 150
    again = json.loads(_aaal("log", "info", str(d), "--json").stdout)
    assert again["cut"] is None and again["topics"] == info["topics"]
    with (d / FLIGHT).open("rb") as fh:
        assert make_reader(fh).get_summary().statistics.message_count == rec["messages"]


def test_that_a_missing_log_is_told_not_raised():
    out = _aaal("log", "export", "/nonexistent/flight", "--csv")
    assert out.returncode == 2 and "no flight.mcap" in out.stderr
