"""Camera frame messages: round trip, and every kind of bad payload refused clearly."""

import numpy as np
import pytest

from mocap.streams.image import ImageDecodeError, ImageMessage, decode_image, encode_image


@pytest.mark.parametrize("shape", [(48, 64), (48, 64, 3)])
def test_that_frames_round_trip_with_their_capture_time(shape):
    img = np.random.default_rng(0).integers(0, 255, shape, dtype=np.uint8)
    out = decode_image(encode_image(ImageMessage(12.345, 7, img)))
    assert out.t_capture_s == 12.345 and out.seq == 7 and np.array_equal(out.image, img)


def test_that_bad_payloads_are_refused():
    good = encode_image(ImageMessage(1.0, 1, np.zeros((4, 4), np.uint8)))
    for bad, why in [(good[:10], "too short"), (b"XXXX" + good[4:], "magic"),
                     (good[:-1], "expected 16"), (good[:5] + b"\x09" + good[6:], "encoding")]:
        with pytest.raises(ImageDecodeError, match=why):
            decode_image(bad)
