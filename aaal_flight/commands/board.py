"""``aaal board``: the ChArUco calibration board as a PNG at print scale."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from aaal_flight.resources import MissingExtra
from aaal_flight.vision.calibration import BoardConfig

_MM_PER_INCH = 25.4


def save_png(path: str, img: np.ndarray, dpi: int) -> None:
    """Grey PNG with its print resolution recorded, so printing at 100 % gives true size."""
    try:
        from PIL import Image  # matplotlib's own dependency: the plots extra
    except ImportError:
        raise MissingExtra("plots", "Pillow") from None

    Image.fromarray(img).save(path, format="PNG", dpi=(dpi, dpi))


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "board", help="write the ChArUco calibration board as a PNG at print scale",
        description="Writes the ChArUco board that 'aaal calibrate' expects. Print it at 100 %% "
                    "(no 'fit to page'), glue it flat, and measure one square: pass the "
                    "measured size to 'aaal calibrate --board'.")
    p.add_argument("--board", default="7x5:0.04:0.03:DICT_5X5_100",
                   help="COLSxROWS[:SQUARE_M:MARKER_M[:DICT]] (default: %(default)s)")
    p.add_argument("--out", default="board.png", help="PNG file (default: %(default)s)")
    p.add_argument("--dpi", type=int, default=300, help="print resolution (default: 300)")
    p.add_argument("--margin-mm", type=float, default=10.0, help="white margin (default: 10)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = BoardConfig.parse(args.board)
    px_per_m = args.dpi / _MM_PER_INCH * 1000.0
    margin_px = int(round(args.margin_mm / _MM_PER_INCH * args.dpi))
    img = cfg.image(px_per_m, margin_px)
    try:
        save_png(args.out, img, args.dpi)
    except OSError as exc:
        print(f"aaal board: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1
    h, w = img.shape
    out = {"path": args.out, "width_mm": w / args.dpi * _MM_PER_INCH,
           "height_mm": h / args.dpi * _MM_PER_INCH, "dpi": args.dpi,
           "squares_x": cfg.squares_x, "squares_y": cfg.squares_y,
           "square_length_m": cfg.square_length_m, "marker_length_m": cfg.marker_length_m,
           "dictionary": cfg.dictionary}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"wrote {args.out}: {out['width_mm']:.1f} x {out['height_mm']:.1f} mm at "
              f"{args.dpi} dpi, {cfg.squares_x}x{cfg.squares_y} squares of "
              f"{cfg.square_length_m * 1000:g} mm, markers {cfg.marker_length_m * 1000:g} mm "
              f"({cfg.dictionary}); print at 100 %")
    return 0
