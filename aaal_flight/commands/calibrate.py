"""``aaal calibrate``: camera intrinsics from ChArUco board images, written as OpenCV YAML or
ROS camera_info YAML (``--format``)."""

from __future__ import annotations

import argparse
import json
import sys

import cv2

from aaal_flight.vision.calibration import (
    BoardConfig,
    CalibrationError,
    calibrate_charuco,
    write_calibration,
)


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "calibrate", help="calibrate the camera from ChArUco board images",
        description="Intrinsic calibration (pinhole + distortion) from images of the board "
                    "printed by 'aaal board'. Reports the RMS reprojection error and refuses a "
                    "calibration above --max-rms-px; writes the OpenCV YAML the camera source "
                    "reads (camera_matrix, distortion_coefficients, image_width, image_height).")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="board images (10-30 views, "
                   "tilted, filling different parts of the frame)")
    p.add_argument("--board", default="7x5:0.04:0.03:DICT_5X5_100",
                   help="COLSxROWS[:SQUARE_M:MARKER_M[:DICT]], as measured on the print "
                        "(default: %(default)s)")
    p.add_argument("--out", default="camera.yaml", help="YAML file (default: %(default)s)")
    p.add_argument("--format", choices=("opencv", "ros"), default="opencv",
                   help="OpenCV FileStorage YAML or ROS camera_info YAML (both are read back "
                        "by the camera source; default: %(default)s)")
    p.add_argument("--max-rms-px", type=float, default=1.0,
                   help="refuse a calibration with a larger RMS error (default: 1.0 px)")
    p.add_argument("--min-images", type=int, default=5,
                   help="usable images needed (default: 5)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    board = BoardConfig.parse(args.board)
    images = []
    for path in args.images:
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            print(f"aaal calibrate: cannot read image {path}", file=sys.stderr)
            return 1
        images.append(img)
    try:
        res = calibrate_charuco(images, board, names=args.images, min_images=args.min_images,
                                max_rms_px=args.max_rms_px)
    except CalibrationError as exc:
        if args.json:
            print(json.dumps({"ok": False, "error": str(exc)}))
        else:
            print(f"aaal calibrate: refused: {exc}", file=sys.stderr)
        return 1
    cal = res.calibration
    write_calibration(args.out, cal, args.format)
    k = cal.camera_matrix
    out = {"ok": True, "path": args.out, "reprojection_error_px": cal.reprojection_error_px,
           "image_width": cal.image_width, "image_height": cal.image_height,
           "fx_px": k[0, 0], "fy_px": k[1, 1], "cx_px": k[0, 2], "cy_px": k[1, 2],
           "distortion": [float(c) for c in cal.distortion], "images_used": res.images_used,
           "images_rejected": list(res.images_rejected),
           "per_image_error_px": list(res.per_image_error_px)}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"calibrated from {res.images_used} images ({len(res.images_rejected)} without "
              f"enough board corners): RMS reprojection error {cal.reprojection_error_px:.3f} px")
        print(f"  fx {k[0, 0]:.1f}  fy {k[1, 1]:.1f}  cx {k[0, 2]:.1f}  cy {k[1, 2]:.1f} px, "
              f"distortion {', '.join(f'{c:.4f}' for c in cal.distortion)}")
        worst = max(range(len(res.per_image_error_px)), key=res.per_image_error_px.__getitem__)
        print(f"  worst image error {res.per_image_error_px[worst]:.3f} px")
        print(f"wrote {args.out}")
    return 0
