"""``aaal pad``: the landing-pad artwork at print scale, PNG and PDF, from the pad config."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from aaal_flight.commands.board import save_png
from mocap.base.tomlconf import build, read_toml
from mocap.scene.pad import PadLayout, pad_image

_MM_PER_INCH = 25.4


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "pad", help="write the landing-pad artwork (PNG and PDF at print scale)",
        description="Draws the landing pad from its geometry (the same config the detector "
                    "fuses the markers with) and writes FILE.png and FILE.pdf. Print at 100 %%; "
                    "the landing point is the pad centre.")
    p.add_argument("--out", required=True, help="output file; .png and .pdf are both written")
    p.add_argument("--layout", help="TOML file with a [pad] table (or a bare one); "
                                    "default: the built-in layout")
    p.add_argument("--dpi", type=int, default=150,
                   help="print resolution (default: 150; a 40 mm marker cell is 40 px)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def load_layout(path: str | None) -> PadLayout:
    if path is None:
        return PadLayout()
    raw = read_toml(path)
    table = raw.get("pad", raw)
    return build(PadLayout, table, source=path, prefix="pad" if "pad" in raw else "")


def write_pad(layout: PadLayout, out: str | Path, dpi: int) -> tuple[Path, Path, float, float]:
    """Write ``out``.png and ``out``.pdf; returns their paths and the size in mm."""
    # Imported here so 'aaal --help' does not pay for matplotlib.
    from aaal_flight.log.figures import pyplot
    plt = pyplot()

    base = Path(out)
    if base.suffix.lower() in (".png", ".pdf"):
        base = base.with_suffix("")
    png, pdf = base.with_suffix(".png"), base.with_suffix(".pdf")
    texel_m = _MM_PER_INCH / 1000.0 / dpi
    img = pad_image(layout, texel_m)
    save_png(str(png), img, dpi)
    x0, x1, y0, y1 = layout.extent_m()
    w_in, h_in = (x1 - x0) / 0.0254, (y1 - y0) / 0.0254
    fig = plt.figure(figsize=(w_in, h_in))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest",
              extent=(0, w_in, 0, h_in))
    ax.set_axis_off()
    fig.savefig(pdf, dpi=dpi, metadata={"Title": "aaal landing pad",
                                         "Subject": "print at 100 %; pad centre = landing point"})
    plt.close(fig)
    return png, pdf, (x1 - x0) * 1000.0, (y1 - y0) * 1000.0


def run(args: argparse.Namespace) -> int:
    layout = load_layout(args.layout)
    try:
        png, pdf, w_mm, h_mm = write_pad(layout, args.out, args.dpi)
    except OSError as exc:
        print(f"aaal pad: {exc}", file=sys.stderr)
        return 1
    out = {"png": str(png), "pdf": str(pdf), "width_mm": w_mm, "height_mm": h_mm,
           "dpi": args.dpi, "dictionary": layout.dictionary,
           "markers": [{"id": m.id, "size_m": m.size_m, "x_m": m.x_m, "y_m": m.y_m,
                        "yaw_rad": m.yaw_rad} for m in layout.markers]}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"wrote {png} and {pdf}: {w_mm:.0f} x {h_mm:.0f} mm, {len(layout.markers)} "
              f"markers ({layout.dictionary}); print at 100 %, the centre is the landing point")
    return 0
