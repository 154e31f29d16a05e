"""Where the map's name labels go: beside each hull, clear of the other labels and hulls.

A pure, greedy placement on axis-aligned boxes in the map's metres (the labels are drawn
at a fixed size in metres, so a placement that is clear holds at every zoom). Each label
tries eight positions around its anchor — right, left, above, below, then the diagonals —
and takes the first that overlaps no label already placed and no hull, trying farther out
(:data:`RINGS`) when all eight are taken; when none is clear it takes the one overlapping
least. Labels are placed in the order given, so the
caller decides who gets the best spots (the fleet first, then objects such as the HVU).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CHAR_WIDTH = 0.62
"""Mean glyph width of the map's label font, as a fraction of its height."""
PAD = 0.35
"""Padding around a label's text (fraction of the font height, each side)."""
RINGS = (1.0, 2.0, 3.0, 4.0, 5.0)
"""Distances tried from the anchor, in gaps: the eight positions beside the hull first,
then the same eight two to five times as far out (crowded fleets)."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in map metres."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def centre(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0

    def overlap(self, other: Box) -> float:
        """Area (m²) shared with ``other``; 0 when they only touch."""
        w = min(self.x1, other.x1) - max(self.x0, other.x0)
        h = min(self.y1, other.y1) - max(self.y0, other.y0)
        return w * h if w > 0 and h > 0 else 0.0


def label_size(text: str, font_height: float) -> tuple[float, float]:
    """(width, height) in metres of ``text`` drawn ``font_height`` m tall, with padding."""
    pad = 2 * PAD * font_height
    return CHAR_WIDTH * font_height * max(len(text), 1) + pad, font_height + pad


def _candidates(x: float, y: float, w: float, h: float, gap: float) -> np.ndarray:
    """(8 × len(RINGS), 4) boxes [x0, y0, x1, y1] of size (w, h) beside (x, y), in order
    of preference: right, left, above, below, then the diagonals, ring by ring."""
    out = []
    for k in RINGS:
        g = gap * k
        d = g / np.sqrt(2.0)
        out += [(x + g, y - h / 2, x + g + w, y + h / 2),
                (x - g - w, y - h / 2, x - g, y + h / 2),
                (x - w / 2, y + g, x + w / 2, y + g + h),
                (x - w / 2, y - g - h, x + w / 2, y - g),
                (x + d, y + d, x + d + w, y + d + h),
                (x - d - w, y + d, x - d, y + d + h),
                (x + d, y - d - h, x + d + w, y - d),
                (x - d - w, y - d - h, x - d, y - d)]
    return np.array(out, dtype=float)


def place_labels(anchors: np.ndarray, sizes: list[tuple[float, float]], *,
                 hull_radius: float, gap: float | None = None) -> list[Box]:
    """A box for each label, beside its anchor and clear of the others where possible.

    Args:
        anchors: (N, 2) label anchors, the hulls' centres (m).
        sizes: N (width, height) label sizes (m), e.g. from :func:`label_size`.
        hull_radius: half the side (m) of the square each hull occupies (its own and
            every other anchor's): no label is put over a hull when it can be helped.
        gap: distance (m) from the anchor to the near edge of its label (default: the
            hull radius, so the label starts where the hull ends).

    Returns:
        N boxes, in the order of ``anchors``.
    """
    pts = np.asarray(anchors, dtype=float).reshape(-1, 2)
    if len(sizes) != len(pts):
        raise ValueError(f"{len(pts)} anchors but {len(sizes)} sizes")
    gap = hull_radius if gap is None else gap
    r = float(hull_radius)
    hulls = np.column_stack([pts - r, pts + r])
    placed = np.zeros((len(pts), 4))
    for n, ((x, y), (w, h)) in enumerate(zip(pts, sizes, strict=True)):
        cands = _candidates(float(x), float(y), float(w), float(h), gap)
        # only boxes within reach of this label's candidates can overlap them
        lo, hi = cands[:, :2].min(axis=0), cands[:, 2:].max(axis=0)
        others = np.vstack([placed[:n], hulls])
        near = others[(others[:, 2] > lo[0]) & (others[:, 0] < hi[0]) &
                      (others[:, 3] > lo[1]) & (others[:, 1] < hi[1])]
        if len(near):
            ow = (np.minimum(cands[:, None, 2], near[None, :, 2])
                  - np.maximum(cands[:, None, 0], near[None, :, 0]))
            oh = (np.minimum(cands[:, None, 3], near[None, :, 3])
                  - np.maximum(cands[:, None, 1], near[None, :, 1]))
            cost = (np.clip(ow, 0.0, None) * np.clip(oh, 0.0, None)).sum(axis=1)
        else:
            cost = np.zeros(len(cands))
        clear = np.flatnonzero(cost <= 0.0)
        placed[n] = cands[clear[0] if len(clear) else int(np.argmin(cost))]
    return [Box(*map(float, b)) for b in placed]


def any_overlap(boxes: list[Box]) -> bool:
    """True if two of ``boxes`` overlap (share a positive area)."""
    return any(a.overlap(b) > 0 for i, a in enumerate(boxes) for b in boxes[i + 1:])
