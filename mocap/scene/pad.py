"""Landing-pad geometry and the follower camera model, shared by the renderer and the detector.

The stub world (``sim_stub/camera_render.py``) draws the pad from this geometry and the app's
detector (``aaal_flight/vision/``) fuses the markers it sees with the same geometry, so the two
can never disagree about where a marker sits. It lives in ``mocap/`` because that is the one
package both sides may import.

Frames
------
* **Pad frame P**: origin at the landing point (what the controller steers to), z up out of the
  pad's top face, x and y in the face. A marker with ``yaw_rad = 0`` is printed with the top
  edge of its image towards +y and its right edge towards +x.
* **Marker frame** (OpenCV's ``SOLVEPNP_IPPE_SQUARE`` convention): origin at the marker centre,
  x right, y up (image top), z out of the face. Its four corners, in ArUco's detection order
  (top-left, top-right, bottom-right, bottom-left), are ``(-s/2, s/2)``, ``(s/2, s/2)``,
  ``(s/2, -s/2)``, ``(-s/2, -s/2)``.
* **Camera frame C** (OpenCV): x right in the image, y down, z along the optical axis.
* **Body frame B**: FLU, as everywhere in the project. ``CameraModel`` holds the camera→body
  extrinsics: ``p_B = R_body_cam · p_C + t_body_cam``.

Default layout
--------------
Nested scales so some marker is always whole in view and large enough in pixels, from ~3 m
down to touchdown (camera ~0.1 m above the face): a 7×7 grid of 40 mm markers on 50 mm pitch
around the landing point (ids 0–48, id 24 on it) and four 200 mm markers outside it (ids
49–52; a cross 0.86 m across with the margin), DICT_4X4_100. With the default 640×480 camera
(HFOV ≈ 65°) the 200 mm markers are ≥ 33 px wide at 3 m, and at 0.1 m the view
(≈ 0.13 m × 0.10 m) holds a whole 40 mm marker anywhere within 0.15 m of the landing point.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Literal

import cv2
import numpy as np

from mocap.base.frames import quat_normalize, quat_to_rotmat
from mocap.base.tomlconf import bounds, positive

ArucoDictionaryName = Literal[
    "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
    "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
    "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
    "DICT_APRILTAG_36h11",
]

# Finest texel of the drawn pad (renderer texture). 0.25 mm keeps a texel below the pixel
# footprint (depth / f) down to 0.125 m with f = 1000 px and puts the default markers on
# whole texels.
PAD_TEXEL_M = 0.00025

# Number of ids in each dictionary (the trailing number of its name, 587 for AprilTag 36h11).
_DICT_SIZE = {"DICT_APRILTAG_36h11": 587}


def dictionary_size(name: str) -> int:
    """How many marker ids the named ArUco dictionary holds."""
    return _DICT_SIZE.get(name, int(name.rsplit("_", 1)[-1]) if name[-1].isdigit() else 0)


def dictionary_bits(name: str) -> int:
    """Side of the marker's bit grid (4 for ``DICT_4X4_*``), without the one-cell black border."""
    if name.startswith("DICT_APRILTAG_36"):
        return 6
    return int(name[5])


@dataclass(frozen=True)
class PadMarker:
    """One square ArUco marker on the pad; ``size_m`` is the outer edge of its black border."""

    id: int = field(default=0, metadata=bounds(0, 1000))
    size_m: float = field(default=0.1, metadata=positive())
    x_m: float = 0.0  # centre, pad frame
    y_m: float = 0.0
    yaw_rad: float = field(default=0.0, metadata=bounds(-math.pi, math.pi))

    def corners_pad_m(self) -> np.ndarray:
        """(4, 3) corners in the pad frame, in ArUco's order (TL, TR, BR, BL), z = 0."""
        h = self.size_m / 2.0
        local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        rot = np.array([[c, -s], [s, c]])
        xy = local @ rot.T + np.array([self.x_m, self.y_m])
        return np.column_stack([xy, np.zeros(4)])

    def half_extent_m(self) -> float:
        """Half-width of the marker's axis-aligned bounding box in the pad frame."""
        h = self.size_m / 2.0
        return h * (abs(math.cos(self.yaw_rad)) + abs(math.sin(self.yaw_rad)))


def _default_markers() -> tuple[PadMarker, ...]:
    # 7×7 grid of 40 mm markers on 50 mm pitch (ids 0–48 row by row from the +y, -x corner;
    # id 24 on the landing point): at 0.1 m camera height a whole one is in view anywhere
    # over the pad's usable radius (0.15 m), and they are 25–50 px wide at 0.4–0.8 m.
    steps = (-0.15, -0.10, -0.05, 0.0, 0.05, 0.10, 0.15)
    grid = tuple(PadMarker(id=7 * r + c, size_m=0.04, x_m=x, y_m=-y)
                 for r, y in enumerate(steps) for c, x in enumerate(steps))
    # Four 200 mm markers outside it (ids 49–52): >= 33 px at 3 m.
    big = tuple(PadMarker(id=49 + i, size_m=0.20, x_m=x, y_m=y)
                for i, (x, y) in enumerate(((0.30, 0.0), (0.0, 0.30), (-0.30, 0.0),
                                            (0.0, -0.30))))
    return grid + big


@dataclass(frozen=True)
class PadLayout:
    """The landing pad: ArUco dictionary and the markers on it (pad frame: see module doc).

    ``margin_m`` is the white border printed around the markers' bounding box; it also keeps
    the quiet zone that ArUco needs around the outer markers.
    """

    dictionary: ArucoDictionaryName = "DICT_4X4_100"
    markers: tuple[PadMarker, ...] = field(default_factory=_default_markers)
    margin_m: float = field(default=0.03, metadata=bounds(0.0, 1.0))

    def __post_init__(self) -> None:
        if not self.markers:
            raise ValueError("markers: the pad needs at least one marker")
        ids = [m.id for m in self.markers]
        if len(set(ids)) != len(ids):
            raise ValueError(f"markers: marker ids must be unique, got {ids}")
        n = dictionary_size(self.dictionary)
        if max(ids) >= n:
            raise ValueError(f"markers: id {max(ids)} is not in {self.dictionary} "
                             f"(ids 0..{n - 1})")
        # Overlapping markers would print over each other and confuse the detector.
        for i, a in enumerate(self.markers):
            for b in self.markers[i + 1:]:
                ha, hb = a.half_extent_m(), b.half_extent_m()
                if abs(a.x_m - b.x_m) < ha + hb and abs(a.y_m - b.y_m) < ha + hb:
                    raise ValueError(f"markers: marker {a.id} and marker {b.id} overlap")

    def marker(self, marker_id: int) -> PadMarker:
        for m in self.markers:
            if m.id == marker_id:
                return m
        raise KeyError(f"marker id {marker_id} is not on the pad")

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(m.id for m in self.markers)

    def extent_m(self) -> tuple[float, float, float, float]:
        """Printed pad rectangle ``(x_min, x_max, y_min, y_max)`` in the pad frame, margin in."""
        xs0 = min(m.x_m - m.half_extent_m() for m in self.markers) - self.margin_m
        xs1 = max(m.x_m + m.half_extent_m() for m in self.markers) + self.margin_m
        ys0 = min(m.y_m - m.half_extent_m() for m in self.markers) - self.margin_m
        ys1 = max(m.y_m + m.half_extent_m() for m in self.markers) + self.margin_m
        return xs0, xs1, ys0, ys1


# Camera under the follower, looking straight down, image top towards the body's nose:
# x_C = -y_B, y_C = -x_B, z_C = -z_B, a rotation of pi about (1, -1, 0)/sqrt(2).
_Q_BODY_CAM_DOWN = (0.0, math.sqrt(0.5), -math.sqrt(0.5), 0.0)


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera with OpenCV distortion and its camera→body extrinsics.

    Intrinsics in pixels (OpenCV: pixel centres at integer coordinates); ``distortion`` is
    OpenCV's ``(k1, k2, p1, p2[, k3...])``. ``q_body_cam_wxyz`` (scalar-first) rotates camera
    vectors into the body FLU frame; ``t_body_cam_m`` is the optical centre in the body frame.
    """

    width_px: int = field(default=640, metadata=bounds(16, 10000))
    height_px: int = field(default=480, metadata=bounds(16, 10000))
    fx_px: float = field(default=500.0, metadata=positive())
    fy_px: float = field(default=500.0, metadata=positive())
    cx_px: float = 319.5
    cy_px: float = 239.5
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    q_body_cam_wxyz: tuple[float, float, float, float] = _Q_BODY_CAM_DOWN
    t_body_cam_m: tuple[float, float, float] = (0.0, 0.0, -0.05)

    def __post_init__(self) -> None:
        if len(self.distortion) not in (4, 5, 8, 12, 14):
            raise ValueError(f"distortion: expected 4, 5, 8, 12 or 14 OpenCV coefficients, "
                             f"got {len(self.distortion)}")
        if abs(math.sqrt(sum(c * c for c in self.q_body_cam_wxyz)) - 1.0) > 1e-3:
            raise ValueError(f"q_body_cam_wxyz: expected a unit quaternion, got "
                             f"{self.q_body_cam_wxyz}")

    @property
    def camera_matrix(self) -> np.ndarray:
        """3×3 intrinsic matrix K."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px],
                         [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.distortion, dtype=float)

    @property
    def has_distortion(self) -> bool:
        return any(c != 0.0 for c in self.distortion)

    @property
    def r_body_cam(self) -> np.ndarray:
        """Rotation matrix camera → body FLU."""
        return quat_to_rotmat(quat_normalize(np.asarray(self.q_body_cam_wxyz)))

    @property
    def t_body_cam(self) -> np.ndarray:
        return np.asarray(self.t_body_cam_m, dtype=float)

    def resized(self, width_px: int, height_px: int) -> CameraModel:
        """The same lens on another sensor size: the horizontal field of view is kept."""
        k = width_px / self.width_px
        return replace(self, width_px=width_px, height_px=height_px, fx_px=self.fx_px * k,
                       fy_px=self.fy_px * k, cx_px=(width_px - 1) / 2.0,
                       cy_px=(height_px - 1) / 2.0)

    def with_intrinsics(self, camera_matrix: np.ndarray, distortion: np.ndarray,
                        width_px: int, height_px: int) -> CameraModel:
        """This camera's extrinsics with calibrated intrinsics (e.g. from the YAML file)."""
        k = np.asarray(camera_matrix, dtype=float)
        return replace(self, width_px=int(width_px), height_px=int(height_px),
                       fx_px=float(k[0, 0]), fy_px=float(k[1, 1]), cx_px=float(k[0, 2]),
                       cy_px=float(k[1, 2]),
                       distortion=tuple(float(c) for c in np.ravel(distortion)))


@functools.lru_cache(maxsize=8)
def pad_image(layout: PadLayout, texel_m: float = PAD_TEXEL_M) -> np.ndarray:
    """The pad artwork as an 8-bit image, ``texel_m`` metres per pixel, top edge towards +y.

    Markers sit at whole pixels when their centres and sizes are multiples of ``texel_m``
    (true for the default layout at the default texel), so their corners are exact.
    """
    x0, x1, y0, y1 = layout.extent_m()
    w, h = int(round((x1 - x0) / texel_m)), int(round((y1 - y0) / texel_m))
    img = np.full((h, w), 255, np.uint8)
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, layout.dictionary))
    for m in layout.markers:
        side = int(round(m.size_m / texel_m))
        marker = cv2.aruco.generateImageMarker(dictionary, m.id, side)
        if m.yaw_rad == 0.0:
            u0 = int(round((m.x_m - m.size_m / 2 - x0) / texel_m))
            v0 = int(round((y1 - (m.y_m + m.size_m / 2)) / texel_m))
            img[v0:v0 + side, u0:u0 + side] = marker
            continue
        # A turned marker: map its image corners onto its corners in the pad image.
        src = np.array([[-0.5, -0.5], [side - 0.5, -0.5], [side - 0.5, side - 0.5]], np.float32)
        corners = m.corners_pad_m()[:3, :2]
        dst = np.column_stack([(corners[:, 0] - x0) / texel_m - 0.5,
                               (y1 - corners[:, 1]) / texel_m - 0.5]).astype(np.float32)
        warped = cv2.warpAffine(marker, cv2.getAffineTransform(src, dst), (w, h),
                                flags=cv2.INTER_AREA, borderValue=255)
        np.minimum(img, warped, out=img)
    img.setflags(write=False)
    return img
