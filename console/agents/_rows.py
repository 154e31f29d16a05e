"""Named rows of one 2-D array: how fleet state and parameters reach compiled kernels.

A class keeps its per-agent quantities as the rows of one C-contiguous (K, N) float
array, ``rows``; :func:`row_views` gives it a property per row name, which reads a view of
that row and assigns by copying into it. A kernel then takes ``rows`` as one argument
(cheap to pass) and code elsewhere still reads and edits ``obj.speed[i]`` by name.
"""

from __future__ import annotations

import numpy as np


def row_views(cls: type, names: tuple[str, ...]) -> None:
    """Give ``cls`` one property per name: row k of ``self.rows`` for names[k]."""
    for k, name in enumerate(names):
        setattr(cls, name, _view(k, name))


def _view(k: int, name: str) -> property:
    def get(self: object) -> np.ndarray:
        return self.rows[k]  # type: ignore[attr-defined]

    def put(self: object, value: np.ndarray | float) -> None:
        self.rows[k] = value  # type: ignore[attr-defined]

    return property(get, put, doc=f"``{name}``: row {k} of ``rows``, (N,).")
