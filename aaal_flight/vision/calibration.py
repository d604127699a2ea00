"""Camera calibration: the ChArUco board, intrinsic calibration, and the YAML file.

Two file formats, told apart by their content: OpenCV ``FileStorage`` YAML with
``camera_matrix`` (3×3), ``distortion_coefficients``, ``image_width`` and ``image_height`` (and,
when written here, ``reprojection_error_px``), the layout that OpenCV's own calibration samples
write; and ROS ``camera_info`` YAML (``camera_calibration``'s output, what most teams already
have: :mod:`aaal_flight.vision.camera_info`).
A missing file, a missing key or a malformed value raises :class:`CalibrationError`
(a :class:`~mocap.base.tomlconf.ConfigError`: ``file: key: problem``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from mocap.base.tomlconf import ConfigError, bounds, build, positive
from mocap.scene.pad import ArucoDictionaryName, CameraModel, dictionary_size


class CalibrationError(ConfigError):
    """A calibration file or a calibration run was refused."""


@dataclass(frozen=True)
class Calibration:
    """Intrinsics of one camera at one resolution."""

    camera_matrix: np.ndarray
    distortion: np.ndarray
    image_width: int
    image_height: int
    reprojection_error_px: float | None = None

    def apply_to(self, camera: CameraModel) -> CameraModel:
        """``camera`` (its extrinsics) with these intrinsics."""
        return camera.with_intrinsics(self.camera_matrix, self.distortion, self.image_width,
                                      self.image_height)


def write_calibration(path: str | Path, cal: Calibration,
                      fmt: Literal["opencv", "ros"] = "opencv") -> None:
    """Write ``cal`` as OpenCV FileStorage YAML or as ROS camera_info YAML."""
    if fmt == "ros":
        from aaal_flight.vision.camera_info import write_camera_info
        write_camera_info(path, cal)
        return
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    if not fs.isOpened():
        raise CalibrationError(str(path), "", "cannot open the file for writing")
    fs.write("image_width", int(cal.image_width))
    fs.write("image_height", int(cal.image_height))
    fs.write("camera_matrix", np.asarray(cal.camera_matrix, dtype=np.float64))
    fs.write("distortion_coefficients",
             np.asarray(cal.distortion, dtype=np.float64).reshape(1, -1))
    if cal.reprojection_error_px is not None:
        fs.write("reprojection_error_px", float(cal.reprojection_error_px))
    fs.release()


def read_calibration(path: str | Path) -> Calibration:
    """Read a calibration YAML (OpenCV or ROS camera_info); refuses a missing file/key or a
    non-physical matrix."""
    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise CalibrationError(src, "", "calibration file not found")
    from aaal_flight.vision.camera_info import is_camera_info, read_camera_info
    if is_camera_info(p):
        return read_camera_info(p)
    try:
        fs = cv2.FileStorage(src, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # the binding reports a parse error either way
        raise CalibrationError(src, "", f"not an OpenCV FileStorage file: {exc}") from None
    if not fs.isOpened():
        raise CalibrationError(src, "", "not an OpenCV FileStorage file")
    try:
        def node(key: str) -> cv2.FileNode:
            n = fs.getNode(key)
            if n.empty() or n.isNone():
                raise CalibrationError(src, key, "missing key")
            return n

        k = node("camera_matrix").mat()
        if k is None or k.shape != (3, 3):
            raise CalibrationError(src, "camera_matrix", "expected a 3x3 matrix")
        d = node("distortion_coefficients").mat()
        if d is None or d.size not in (4, 5, 8, 12, 14):
            raise CalibrationError(src, "distortion_coefficients",
                                   "expected 4, 5, 8, 12 or 14 coefficients")
        w, h = node("image_width"), node("image_height")
        if not (w.isInt() and h.isInt()):
            raise CalibrationError(src, "image_width", "expected integer image_width and "
                                                       "image_height")
        width, height = int(w.real()), int(h.real())
        rms_node = fs.getNode("reprojection_error_px")
        rms = None if rms_node.empty() else float(rms_node.real())
    finally:
        fs.release()
    return checked(src, k, d, width, height, rms)


def checked(src: str, k: np.ndarray, d: np.ndarray, width: int, height: int,
            rms: float | None) -> Calibration:
    """The calibration, once its matrix is a camera's for that image and its numbers finite."""
    if not (width > 0 and height > 0):
        raise CalibrationError(src, "image_width", f"expected a positive image size, got "
                                                   f"{width}x{height}")
    if not (k[0, 0] > 0 and k[1, 1] > 0 and 0 < k[0, 2] < width and 0 < k[1, 2] < height):
        raise CalibrationError(src, "camera_matrix", f"not a camera matrix for a "
                                                     f"{width}x{height} image: {k.tolist()}")
    if not np.all(np.isfinite(d)):
        raise CalibrationError(src, "distortion_coefficients", "expected finite numbers")
    return Calibration(k.astype(float), d.ravel().astype(float), width, height, rms)


@dataclass(frozen=True)
class BoardConfig:
    """A ChArUco calibration board: squares across × down, square and marker edges in m."""

    squares_x: int = field(default=7, metadata=bounds(3, 100))
    squares_y: int = field(default=5, metadata=bounds(3, 100))
    square_length_m: float = field(default=0.04, metadata=positive())
    marker_length_m: float = field(default=0.03, metadata=positive())
    # Another dictionary than the pad's, so a pad in view never feeds the calibration.
    dictionary: ArucoDictionaryName = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.marker_length_m >= self.square_length_m:
            raise ValueError("marker_length_m must be smaller than square_length_m")
        if self.squares_x * self.squares_y // 2 > dictionary_size(self.dictionary):
            raise ValueError(f"{self.dictionary} has too few markers for the board")

    @staticmethod
    def parse(spec: str) -> BoardConfig:
        """``COLSxROWS[:SQUARE_M:MARKER_M[:DICT]]``, e.g. ``7x5:0.04:0.03:DICT_5X5_100``."""
        m = re.fullmatch(r"(\d+)x(\d+)(?::([\d.]+):([\d.]+))?(?::(\w+))?", spec.strip())
        if not m:
            raise CalibrationError("--board", spec, "expected COLSxROWS[:SQUARE_M:MARKER_M"
                                                    "[:DICT]], e.g. 7x5:0.04:0.03:DICT_5X5_100")
        kw: dict = {"squares_x": int(m[1]), "squares_y": int(m[2])}
        if m[3]:
            kw.update(square_length_m=float(m[3]), marker_length_m=float(m[4]))
        if m[5]:
            kw["dictionary"] = m[5]
        return build(BoardConfig, kw, source="--board")

    def board(self) -> cv2.aruco.CharucoBoard:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length_m,
                                      self.marker_length_m, d)

    def image(self, px_per_m: float, margin_px: int = 0) -> np.ndarray:
        """The board drawn at ``px_per_m`` (origin top-left, x right, y down: OpenCV's board
        frame), with a white margin."""
        w = int(round(self.squares_x * self.square_length_m * px_per_m))
        h = int(round(self.squares_y * self.square_length_m * px_per_m))
        img = self.board().generateImage((w, h), marginSize=0, borderBits=1)
        return cv2.copyMakeBorder(img, margin_px, margin_px, margin_px, margin_px,
                                  cv2.BORDER_CONSTANT, value=255)


@dataclass(frozen=True)
class CalibrationResult:
    calibration: Calibration
    images_used: int
    images_rejected: tuple[str, ...]  # names of images with too few board corners
    per_image_error_px: tuple[float, ...]


def calibrate_charuco(images: Sequence[np.ndarray], board_cfg: BoardConfig,
                      names: Sequence[str] | None = None, min_corners: int = 6,
                      min_images: int = 5, max_rms_px: float = 1.0,
                      fit_k3: bool = False) -> CalibrationResult:
    """Intrinsic calibration from ChArUco board views (OpenCV ``calibrateCamera``).

    Refuses (``CalibrationError``) too few usable images or an RMS reprojection error above
    ``max_rms_px``: a poor calibration biases every pose the camera measures. ``k3`` stays 0
    unless ``fit_k3``: for ordinary (non-fisheye) lenses it mostly fits noise and bends the
    model in the image corners the board rarely reaches.
    """
    names = list(names) if names is not None else [f"image {i}" for i in range(len(images))]
    board = board_cfg.board()
    detector = cv2.aruco.CharucoDetector(board)
    obj_pts, img_pts, rejected = [], [], []
    size = None
    for img, name in zip(images, names, strict=True):
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if size is None:
            size = gray.shape[::-1]
        elif gray.shape[::-1] != size:
            raise CalibrationError(name, "", f"image size {gray.shape[::-1]} differs from the "
                                             f"first image's {size}")
        ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
        if ch_ids is None or len(ch_ids) < min_corners:
            rejected.append(name)
            continue
        o, i = board.matchImagePoints(ch_corners, ch_ids)
        obj_pts.append(o.astype(np.float32))
        img_pts.append(i.astype(np.float32))
    if len(obj_pts) < min_images:
        raise CalibrationError("calibration", "images",
                               f"only {len(obj_pts)} images show >= {min_corners} board corners,"
                               f" need {min_images}")
    flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, size, None, None,
                                                     flags=flags)
    per_image = []
    for o, i, rv, tv in zip(obj_pts, img_pts, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(o, rv, tv, k, dist)
        per_image.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2)
                                                       - i.reshape(-1, 2)) ** 2, axis=1)))))
    if not rms <= max_rms_px:
        raise CalibrationError("calibration", "reprojection_error_px",
                               f"RMS reprojection error {rms:.3f} px exceeds {max_rms_px} px: "
                               "refusing a poor calibration (blurred or mis-detected images?)")
    cal = Calibration(k, dist.ravel(), int(size[0]), int(size[1]), float(rms))
    return CalibrationResult(cal, len(obj_pts), tuple(rejected), tuple(per_image))
