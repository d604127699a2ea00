"""The pose message and its binary/JSON forms."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mocap.base.tomlconf import ConfigError, build
from mocap.streams import schema
from mocap.streams.schema import KeyConfig, MocapDecodeError, PoseMessage


def _msg(**kw) -> PoseMessage:
    base = dict(body="follower", t_capture_s=12.5, p_enu_m=(1.0, -2.0, 3.0),
                q_wxyz=(math.cos(0.3), 0.0, 0.0, math.sin(0.3)), v_enu_m_s=(0.1, 0.2, -0.3),
                quality=0.75, occluded=False, seq=42, publisher_id=0xDEADBEEF01234567)
    base.update(kw)
    return PoseMessage(**base)


def test_that_a_payload_laid_out_by_the_documented_layout_decodes_field_by_field() -> None:
    # Built by hand from the docstring's table, not by the encoder.
    name = b"carrier"
    payload = (b"AM" + bytes([1, 0b11]) + struct.pack("<I", 7) + struct.pack("<Q", 99)
               + struct.pack("<d", 1.5) + struct.pack("<d", float("nan"))
               + struct.pack("<3d", 1, 2, 3) + struct.pack("<4d", 0, 1, 0, 0)
               + struct.pack("<3d", 4, 5, 6) + struct.pack("<f", 0.5) + bytes([len(name)]) + name)
    msg = schema.decode(payload)
    assert msg.body == "carrier" and msg.seq == 7 and msg.publisher_id == 99
    assert msg.t_capture_s == 1.5 and msg.t_receive_s is None
    assert msg.p_enu_m == (1, 2, 3) and msg.q_wxyz == (0, 1, 0, 0)
    assert msg.v_enu_m_s == (4, 5, 6) and msg.occluded and msg.quality == 0.5


def test_that_encode_decode_round_trips_including_absent_velocity() -> None:
    for m in (_msg(), _msg(v_enu_m_s=None, occluded=True), _msg(t_receive_s=13.0)):
        assert schema.decode(schema.encode(m)) == m
        assert schema.from_json(schema.to_json(m)) == m


@given(p=st.tuples(*[st.floats(-1e3, 1e3)] * 3),
       q=st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(c * c for c in q) > 0.01),
       seq=st.integers(0, 2**32 - 1), body=st.text(
           st.characters(blacklist_characters="/*$?#", blacklist_categories=("Cs", "Zs", "Cc")),
           min_size=1, max_size=40))
def test_that_any_valid_message_survives_the_binary_form(p, q, seq, body) -> None:
    n = math.sqrt(sum(c * c for c in q))
    m = _msg(p_enu_m=p, q_wxyz=tuple(c / n for c in q), seq=seq, body=body)
    assert schema.decode(schema.encode(m)) == m


def test_that_the_encoding_is_compact() -> None:
    assert len(schema.encode(_msg(body="f"))) == schema.HEADER_SIZE + 1 <= 120


@pytest.mark.parametrize("mutate, words", [
    (lambda b: b[:50], "shorter"),
    (lambda b: b"XX" + b[2:], "magic"),
    (lambda b: b[:2] + bytes([9]) + b[3:], "version"),
    (lambda b: b[:3] + bytes([0x80]) + b[4:], "flag"),
    (lambda b: b + b"x", "expected"),
    (lambda b: b[:-1] + b"\xff", "UTF-8"),
    (lambda b: b[:56] + struct.pack("<d", 2.0) + b[64:], "unit quaternion"),
    (lambda b: b[:32] + struct.pack("<d", float("inf")) + b[40:], "finite"),
])
def test_that_malformed_payloads_raise_a_decode_error_saying_why(mutate, words) -> None:
    good = schema.encode(_msg(body="abc"))
    with pytest.raises(MocapDecodeError, match=words):
        schema.decode(mutate(good))


def test_that_bad_json_raises_a_decode_error_naming_the_field() -> None:
    with pytest.raises(MocapDecodeError, match="JSON"):
        schema.from_json("{not json")
    with pytest.raises(MocapDecodeError, match="missing field 'q_wxyz'"):
        schema.from_json('{"body":"a","t_capture_s":1,"p_enu_m":[0,0,0]}')
    with pytest.raises(MocapDecodeError, match="unknown field 'speed'"):
        schema.from_json('{"body":"a","t_capture_s":1,"p_enu_m":[0,0,0],'
                         '"q_wxyz":[1,0,0,0],"speed":3}')
    with pytest.raises(MocapDecodeError, match="p_enu_m"):
        schema.from_json('{"body":"a","t_capture_s":1,"p_enu_m":[0,0],"q_wxyz":[1,0,0,0]}')


@pytest.mark.parametrize("body", ["", "a/b", "a*", " x", "$x"])
def test_that_body_names_unfit_for_a_key_are_refused(body: str) -> None:
    with pytest.raises(ValueError):
        _msg(body=body)


def test_that_keys_are_built_and_parsed_with_a_configurable_prefix() -> None:
    k = KeyConfig()
    assert k.pose_key("follower") == "aaal/mocap/follower/pose"
    assert k.all_poses_key() == "aaal/mocap/*/pose"
    assert k.body_of("aaal/mocap/follower/pose") == "follower"
    arena = build(KeyConfig, {"prefix": "arena3/rigid"}, source="arena.toml")
    assert arena.pose_key("cf1") == "arena3/rigid/cf1/pose"
    assert arena.body_of("arena3/rigid/cf1/pose") == "cf1"
    with pytest.raises(ValueError):
        arena.body_of("aaal/mocap/cf1/pose")
    with pytest.raises(ConfigError, match="arena.toml: prefx: unknown key"):
        build(KeyConfig, {"prefx": "x"}, source="arena.toml")
    with pytest.raises(ConfigError, match="arena.toml"):
        build(KeyConfig, {"prefix": "a/*"}, source="arena.toml")
