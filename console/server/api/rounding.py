"""JSON answers with floats rounded to what they mean: ``6.6``, not ``6.6000000000000005``.

Sim time is a sum of ticks (0.1 + 0.1 + …), so its binary value carries noise in the
16th digit that ``json`` prints faithfully. Every float of an answer is rounded to
:data:`SIGNIFICANT` significant digits, which keeps what any value here means (a
position to 1e-6 m at 1,000 km, a latitude to 1e-10 degree) and drops that noise.
"""

from __future__ import annotations

import json
import math
from typing import Any

from fastapi.responses import JSONResponse

SIGNIFICANT = 12
"""Significant digits kept of every float in an API answer."""


def rounded(value: Any) -> Any:
    """``value`` (JSON-ready: dicts, lists, scalars) with each finite float rounded to
    :data:`SIGNIFICANT` significant digits."""
    if isinstance(value, float):
        return float(f"{value:.{SIGNIFICANT}g}") if math.isfinite(value) else value
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [rounded(v) for v in value]
    return value


class RoundedJSONResponse(JSONResponse):
    """The API's JSON response: :func:`rounded` floats, compact, UTF-8."""

    def render(self, content: Any) -> bytes:
        return json.dumps(rounded(content), ensure_ascii=False, allow_nan=False,
                          separators=(",", ":")).encode("utf-8")
