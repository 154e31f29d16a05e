"""Lazy public faces for the server's packages (PEP 562 module ``__getattr__``)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_attributes(package: str, public: Mapping[str, tuple[str, ...]]
                    ) -> tuple[Callable[[str], Any], list[str]]:
    """A module ``__getattr__`` for ``package`` and its ``__all__``.

    ``public`` maps each module to the public names it provides, as an import statement
    would; each name is imported from its module on first use, so that importing one part
    of the server does not import the rest (viser, FastAPI).

    Example::

        __getattr__, __all__ = lazy_attributes(__name__, {
            "console.server.runner": ("Runner", "make_simulation"),
        })
    """
    where = {name: module for module, names in public.items() for name in names}

    def attribute(name: str) -> Any:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(module), name)

    return attribute, sorted(where)
