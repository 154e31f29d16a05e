"""Axis ticks and labels around the console's numpy-drawn plots (bifurcation, IvP polar).

Those plots are drawn pixel by pixel for speed (:mod:`console.server.ui.panels`); these
functions put a margin around such an image and write its tick values with Pillow's
built-in font (a few ms; no matplotlib figure).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from matplotlib.ticker import MaxNLocator

TICK = (90, 90, 90)
TEXT = (40, 40, 40)
BACK = (255, 255, 255)
FONT_PX = 11


@functools.cache
def _font() -> Any:
    """DejaVu Sans (shipped with matplotlib: it has ⟨, φ and −), else Pillow's own."""
    from matplotlib import font_manager
    from PIL import ImageFont

    try:
        return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), FONT_PX)
    except OSError:
        return ImageFont.load_default(size=FONT_PX)


def tick_text(v: float) -> str:
    """A tick value as short text: ``0``, ``0.5``, ``1.25``, ``−0.2``."""
    if abs(v) < 1e-12:
        return "0"
    return f"{v:.3g}".replace("-", "−")


def ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About ``n`` nice tick values within [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return []
    return [float(t) for t in MaxNLocator(n).tick_values(lo, hi) if lo - 1e-12 <= t <= hi + 1e-12]


def cartesian(img: np.ndarray, ranges: tuple[float, float, float, float], *, pad: int,
              xlabel: str, ylabel: str) -> np.ndarray:
    """``img`` with x and y tick labels in a margin below and left of it.

    Args:
        img: (H, W, 3) uint8 plot whose data area is inset ``pad`` px on every side.
        ranges: (x_lo, x_hi, y_lo, y_hi) of that data area.
        pad: the inset (px).
        xlabel: the x axis' name and unit, written at the bottom right.
        ylabel: the y axis' name, written at the top left.
    """
    from PIL import Image, ImageDraw

    h, w = img.shape[:2]
    left, bottom, top = 40, 30, 16
    out = Image.new("RGB", (w + left, h + bottom + top), BACK)
    out.paste(Image.fromarray(img), (left, top))
    draw = ImageDraw.Draw(out)
    font = _font()
    x_lo, x_hi, y_lo, y_hi = ranges
    for v in ticks(x_lo, x_hi, 6):
        px = left + pad + (v - x_lo) / (x_hi - x_lo) * (w - 2 * pad)
        draw.line([(px, top + h - pad), (px, top + h - pad + 4)], fill=TICK)
        draw.text((px, top + h + 1), tick_text(v), fill=TEXT, font=font, anchor="mt")
    for v in ticks(y_lo, y_hi, 5):
        py = top + pad + (y_hi - v) / (y_hi - y_lo) * (h - 2 * pad)
        draw.line([(left + pad - 4, py), (left + pad, py)], fill=TICK)
        draw.text((left + pad - 6, py), tick_text(v), fill=TEXT, font=font, anchor="rm")
    draw.text((left + w - 2, top + h + bottom - 1), xlabel, fill=TEXT, font=font,
              anchor="rd")
    draw.text((2, 1), ylabel, fill=TEXT, font=font, anchor="la")
    return np.asarray(out, dtype=np.uint8)


def polar(img: np.ndarray, vmax: float, *, margin: int = 30) -> np.ndarray:
    """A square polar plot (north up, radius 0..``vmax`` m/s to the rim) with course
    labels (0°, 90°, 180°, 270°) outside the rim and speed labels on the rings."""
    from PIL import Image, ImageDraw

    size = img.shape[0]
    out = Image.new("RGB", (size + 2 * margin, size + 2 * margin), BACK)
    out.paste(Image.fromarray(img), (margin, margin))
    draw = ImageDraw.Draw(out)
    font = _font()
    c = margin + (size - 1) / 2
    r = (size - 1) / 2
    for deg, anchor in ((0, "md"), (90, "lm"), (180, "ma"), (270, "rm")):
        x = c + (r + 3) * math.sin(math.radians(deg))
        y = c - (r + 3) * math.cos(math.radians(deg))
        draw.text((x, y), f"{deg}°", fill=TEXT, font=font, anchor=anchor)
    if vmax > 0:
        for k in range(1, int(vmax) + 1):
            y = c - r * k / vmax
            draw.text((c + 3, y + 1), f"{k}", fill=BACK, font=font, anchor="la")
        draw.text((out.width - 2, out.height - 1), "m/s", fill=TEXT, font=font, anchor="rd")
    return np.asarray(out, dtype=np.uint8)
