"""NatNet 3.0–4.x parsing, checked against OptiTrack's own decoder (``natnetsdk``)."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap.bridges import natnet_wire as w
from tests.mocap.bridges import natnet_build as nb

natnetsdk = pytest.importorskip("natnetsdk.NatNetClient")

VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1), (4, 2)]
BODIES = [(1, (1.0, 2.0, 3.0), (0.0, 0.70710677, 0.0, 0.70710677), 0.001, True),
          (2, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, False),
          (7, (-4.5, 0.25, 1e3), (0.5, 0.5, 0.5, 0.5), 0.0125, True)]


def oracle_frame(datagram: bytes, version: tuple[int, int]):
    """The SDK's decoding of a frame: (bytes used, MoCapData)."""
    c = natnetsdk.NatNetClient()
    return c._NatNetClient__unpack_mocap_data(datagram[4:], len(datagram) - 4, *version)


def oracle_modeldefs(datagram: bytes, version: tuple[int, int]):
    c = natnetsdk.NatNetClient()
    return c._NatNetClient__unpack_data_descriptions(datagram[4:], len(datagram) - 4, *version)


def _same_bodies(ours: w.NatNetFrame, sdk) -> None:
    theirs = sdk.rigid_body_data.rigid_body_list
    assert [rb.id for rb in ours.rigid_bodies] == [rb.id_num for rb in theirs]
    for a, b in zip(ours.rigid_bodies, theirs, strict=True):
        assert a.position_m == tuple(b.pos)
        assert a.q_xyzw == tuple(b.rot)
        assert a.mean_marker_error_m == b.error
        assert a.tracking_valid == b.tracking_valid


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("extras", [True, False])
def test_that_frames_of_every_version_decode_as_the_sdk_decodes_them(version, extras) -> None:
    data = nb.frame(version, BODIES, frame_number=4242, params=0x02, extras=extras)
    used, sdk = oracle_frame(data, version)
    assert used == len(data) - 4 - 4  # the SDK leaves the 4-byte end-of-data tag
    ours = w.parse_frame(data, version)
    _same_bodies(ours, sdk)
    assert ours.frame_number == sdk.prefix_data.frame_number == 4242
    assert ours.timestamp_s == sdk.suffix_data.timestamp
    assert ours.stamp_mid_exposure == sdk.suffix_data.stamp_camera_mid_exposure
    assert ours.stamp_transmit == sdk.suffix_data.stamp_transmit
    assert ours.models_changed and sdk.suffix_data.tracked_models_changed


@settings(deadline=None, max_examples=60)
@given(version=st.sampled_from(VERSIONS),
       bodies=st.lists(st.tuples(
           st.integers(-2**31, 2**31 - 1),
           st.tuples(*[st.floats(-1e4, 1e4, width=32)] * 3),
           st.tuples(*[st.floats(-1, 1, width=32)] * 4),
           st.floats(0, 1, width=32), st.booleans()), max_size=8))
def test_that_random_rigid_bodies_decode_as_the_sdk_decodes_them(version, bodies) -> None:
    data = nb.frame(version, bodies, end_tag=False)
    _same_bodies(w.parse_frame(data, version), oracle_frame(data, version)[1])


@pytest.mark.parametrize("version", VERSIONS)
def test_that_model_definitions_give_the_sdk_names(version) -> None:
    data = nb.modeldef(version, [(1, "follower"), (2, "carrier"), (9, "Rigid Body 9")])
    used, sdk = oracle_modeldefs(data, version)
    assert used == len(data) - 4
    sdk_names = [(rb.id_num, rb.sz_name.decode()) for rb in sdk.rigid_body_list]
    assert list(w.parse_modeldefs(data, version).rigid_bodies) == sdk_names
    assert sdk_names == [(1, "follower"), (2, "carrier"), (9, "Rigid Body 9")]


def test_that_server_info_gives_version_and_clock() -> None:
    info = w.parse_server_info(nb.server_info((4, 1, 0, 0), clock_hz=3_000_000, data_port=1600))
    assert info.app_name == "Motive" and info.natnet_version == (4, 1, 0, 0)
    assert info.clock_frequency_hz == 3_000_000 and info.data_port == 1600
    assert info.multicast_group == "239.255.42.99"


def test_that_the_connect_packet_is_the_sdks() -> None:
    class Sock:
        def sendto(self, data, addr):
            self.data = data
            return len(data)

    s = Sock()
    c = natnetsdk.NatNetClient()
    c.send_request(s, c.NAT_CONNECT, "", ("127.0.0.1", 1510))
    assert w.connect_packet((4, 1)) == s.data
    c.send_request(s, c.NAT_KEEPALIVE, "", ("127.0.0.1", 1510))
    assert w.request_packet(w.NAT_KEEPALIVE) == s.data
    c.send_request(s, c.NAT_REQUEST_MODELDEF, "", ("127.0.0.1", 1510))
    assert w.request_packet(w.NAT_REQUEST_MODELDEF) == s.data


@pytest.mark.parametrize("version", VERSIONS)
def test_that_every_truncation_is_refused(version) -> None:
    good = nb.frame(version, BODIES[:2])
    for cut in range(0, len(good) - 4):  # the end-of-data tag is optional
        bad = good[:cut]
        if len(bad) >= 4:  # keep the header honest, so the parser must find the cut itself
            bad = struct.pack("<HH", 7, len(bad) - 4) + bad[4:]
        with pytest.raises(w.NatNetError):
            w.parse_frame(bad, version)


@pytest.mark.parametrize("sent, read", [((4, 1), (3, 0)), ((4, 1), (4, 0)), ((3, 0), (4, 1)),
                                        ((4, 0), (4, 1)), ((3, 0), (4, 0)), ((4, 0), (3, 0))])
def test_that_a_frame_of_another_version_is_refused_not_misread(sent, read) -> None:
    with pytest.raises(w.NatNetError):
        w.parse_frame(nb.frame(sent, BODIES), read)


def test_that_unsupported_versions_and_other_messages_are_refused() -> None:
    for v in [(2, 9), (5, 0), (0, 0)]:
        with pytest.raises(w.NatNetError, match="not supported"):
            w.parse_frame(nb.frame((3, 0), []), v)
    good = nb.frame((3, 0), [])
    with pytest.raises(w.NatNetError, match="message id"):
        w.parse_frame(struct.pack("<HH", 5, len(good) - 4) + good[4:], (3, 0))
    with pytest.raises(w.NatNetError, match="payload bytes"):
        w.parse_frame(good + b"\0", (3, 0))
    with pytest.raises(w.NatNetError):
        w.parse_version("four")


def test_that_a_lying_section_byte_count_is_refused() -> None:
    data = bytearray(nb.frame((4, 1), BODIES))
    # The rigid-body byte count follows the frame number (4), two empty... find it by value.
    rb_size = struct.pack("<ii", len(BODIES), 38 * len(BODIES))
    at = bytes(data).index(rb_size)
    data[at + 4:at + 8] = struct.pack("<i", 38 * len(BODIES) + 2)
    with pytest.raises(w.NatNetError, match="byte count"):
        w.parse_frame(bytes(data), (4, 1))


def test_that_bad_model_definitions_are_refused() -> None:
    good = nb.modeldef((4, 1), [(1, "a")])
    for cut in range(5, len(good)):
        bad = struct.pack("<HH", 5, cut - 4) + good[4:cut]
        with pytest.raises(w.NatNetError):
            w.parse_modeldefs(bad, (4, 1))
    with pytest.raises(w.NatNetError, match="repeat"):
        w.parse_modeldefs(nb.modeldef((4, 1), [(1, "a"), (1, "b")]), (4, 1))
    # Before 4.1 a force plate description has no byte count and cannot be stepped over.
    p = struct.pack("<ii", 1, 3) + b"\0" * 40
    with pytest.raises(w.NatNetError, match="type 3"):
        w.parse_modeldefs(struct.pack("<HH", 5, len(p)) + p, (3, 0))
