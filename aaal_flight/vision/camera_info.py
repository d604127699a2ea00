"""ROS ``camera_info`` calibration YAML (``sensor_msgs/CameraInfo`` as ``camera_calibration``
and ``camera_info_manager`` write it), read and written.

The keys: ``image_width``, ``image_height``, ``camera_name``, ``camera_matrix`` (rows 3, cols 3,
``data`` row-major), ``distortion_model`` (``plumb_bob`` or ``rational_polynomial``: OpenCV's
own coefficient order k1 k2 p1 p2 k3 [k4 k5 k6]), ``distortion_coefficients``,
``rectification_matrix`` and ``projection_matrix`` (a monocular camera: identity and
``[K | 0]``). ``equidistant`` (fisheye) is refused: the detector undistorts with the pinhole
model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from aaal_flight.vision.calibration import Calibration, CalibrationError, checked

_MODELS = {"plumb_bob": (4, 5), "rational_polynomial": (8,)}


def is_camera_info(path: str | Path) -> bool:
    """True when the file looks like camera_info YAML (not OpenCV FileStorage)."""
    head = Path(path).read_bytes()[:4096]
    if head.lstrip().startswith(b"%YAML:1.0") or b"!!opencv-matrix" in head:
        return False
    return b"camera_matrix" in head and b"data" in head


def _matrix(src: str, doc: dict[str, Any], key: str, shape: tuple[int, int] | None
            ) -> np.ndarray:
    node = doc.get(key)
    if not isinstance(node, dict) or "data" not in node:
        raise CalibrationError(src, key, "missing key (expected rows, cols and data)")
    try:
        data = np.asarray(node["data"], dtype=float).ravel()
        rows, cols = int(node.get("rows", 1)), int(node.get("cols", data.size))
    except (TypeError, ValueError) as exc:
        raise CalibrationError(src, key, f"expected numbers: {exc}") from None
    if rows * cols != data.size:
        raise CalibrationError(src, key, f"rows {rows} × cols {cols} but {data.size} values")
    m = data.reshape(rows, cols)
    if shape is not None and m.shape != shape:
        raise CalibrationError(src, key, f"expected a {shape[0]}x{shape[1]} matrix, got "
                                         f"{rows}x{cols}")
    return m


def read_camera_info(path: str | Path) -> Calibration:
    src = str(path)
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise CalibrationError(src, "", f"not valid YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise CalibrationError(src, "", "expected a camera_info mapping")
    for key in ("image_width", "image_height"):
        if not isinstance(doc.get(key), int) or isinstance(doc.get(key), bool):
            raise CalibrationError(src, key, "expected an integer")
    model = doc.get("distortion_model", "plumb_bob")
    if model not in _MODELS:
        raise CalibrationError(src, "distortion_model", f"{model!r} is not supported, expected "
                               f"one of {', '.join(_MODELS)} (the pinhole model)")
    k = _matrix(src, doc, "camera_matrix", (3, 3))
    d = _matrix(src, doc, "distortion_coefficients", None).ravel()
    if d.size not in _MODELS[model]:
        raise CalibrationError(src, "distortion_coefficients",
                               f"{model} has {' or '.join(map(str, _MODELS[model]))} "
                               f"coefficients, got {d.size}")
    if "rectification_matrix" in doc:
        r = _matrix(src, doc, "rectification_matrix", (3, 3))
        if not np.allclose(r, np.eye(3), atol=1e-9):
            raise CalibrationError(src, "rectification_matrix", "a stereo rectification is "
                                   "not supported (expected identity: a monocular camera)")
    return checked(src, k, d, int(doc["image_width"]), int(doc["image_height"]), None)


def write_camera_info(path: str | Path, cal: Calibration, camera_name: str = "camera") -> None:
    k = np.asarray(cal.camera_matrix, dtype=float)
    d = np.asarray(cal.distortion, dtype=float).ravel()
    model = "rational_polynomial" if d.size == 8 else "plumb_bob"
    if d.size not in (4, 5, 8):
        raise CalibrationError(str(path), "distortion_coefficients",
                               f"{d.size} coefficients have no camera_info model (4, 5 or 8)")
    p = np.hstack([k, np.zeros((3, 1))])

    def mat(m: np.ndarray) -> dict[str, Any]:
        m2 = np.atleast_2d(m)
        return {"rows": int(m2.shape[0]), "cols": int(m2.shape[1]),
                "data": [float(x) for x in m2.ravel()]}

    doc = {"image_width": int(cal.image_width), "image_height": int(cal.image_height),
           "camera_name": camera_name, "camera_matrix": mat(k), "distortion_model": model,
           "distortion_coefficients": mat(d.reshape(1, -1)),
           "rectification_matrix": mat(np.eye(3)), "projection_matrix": mat(p)}
    try:
        Path(path).write_text(yaml.safe_dump(doc, sort_keys=False))
    except OSError as exc:
        raise CalibrationError(str(path), "", f"cannot write the file: {exc}") from None
