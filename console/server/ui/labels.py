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


def _candidates(x: float, y: float, w: float, h: float, gap: float) -> list[Box]:
    """Boxes of size (w, h) beside (x, y), ``gap`` m clear of it, in order of preference."""
    right = Box(x + gap, y - h / 2, x + gap + w, y + h / 2)
    left = Box(x - gap - w, y - h / 2, x - gap, y + h / 2)
    above = Box(x - w / 2, y + gap, x + w / 2, y + gap + h)
    below = Box(x - w / 2, y - gap - h, x + w / 2, y - gap)
    d = gap / np.sqrt(2.0)
    ne = Box(x + d, y + d, x + d + w, y + d + h)
    nw = Box(x - d - w, y + d, x - d, y + d + h)
    se = Box(x + d, y - d - h, x + d + w, y - d)
    sw = Box(x - d - w, y - d - h, x - d, y - d)
    return [right, left, above, below, ne, nw, se, sw]


def _overlaps(box: np.ndarray, others: np.ndarray) -> float:
    """Total area (m²) ``box`` (4,) shares with the rows of ``others`` (K, 4)."""
    if len(others) == 0:
        return 0.0
    w = np.minimum(box[2], others[:, 2]) - np.maximum(box[0], others[:, 0])
    h = np.minimum(box[3], others[:, 3]) - np.maximum(box[1], others[:, 1])
    return float(np.sum(np.clip(w, 0.0, None) * np.clip(h, 0.0, None)))


def place_labels(anchors: np.ndarray, sizes: list[tuple[float, float]], *,
                 hull_radius: float, gap: float | None = None) -> list[Box]:
    """A box for each label, beside its anchor and clear of the others where possible.

    Args:
        anchors: (N, 2) label anchors, the hulls' centres (m).
        sizes: N (width, height) label sizes (m), e.g. from :func:`label_size`.
        hull_radius: radius (m) of the square each hull occupies (its own and every
            other anchor's): no label is put over a hull when it can be helped.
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
    placed = np.zeros((0, 4))
    out: list[Box] = []
    for (x, y), (w, h) in zip(pts, sizes, strict=True):
        best, best_cost = None, np.inf
        rings = [c for k in RINGS for c in _candidates(float(x), float(y), float(w),
                                                         float(h), gap * k)]
        for cand in rings:
            arr = np.array([cand.x0, cand.y0, cand.x1, cand.y1])
            cost = _overlaps(arr, placed) + _overlaps(arr, hulls)
            if cost < best_cost:
                best, best_cost = cand, cost
            if cost <= 0.0:
                break
        assert best is not None
        out.append(best)
        placed = np.vstack([placed, [best.x0, best.y0, best.x1, best.y1]])
    return out


def any_overlap(boxes: list[Box]) -> bool:
    """True if two of ``boxes`` overlap (share a positive area)."""
    return any(a.overlap(b) > 0 for i, a in enumerate(boxes) for b in boxes[i + 1:])
