"""Named layouts of the packed buffers the compiled kernels share with their Python callers.

A packed buffer (one float64 or int64 array holding several small fields, so that a kernel
call boxes one argument instead of ten) is declared once, as an ordered list of
``(name, width)`` fields. :class:`Layout` turns that list into

* ``layout.at``: an :class:`enum.IntEnum` of the fields' start offsets plus ``SIZE``, which
  numba compiles as integer constants (``buf[II.CK]``, ``ff[FF.MP + 5]``), and
* ``layout.slice(name)`` / ``layout.view(buf, name)`` for the numpy side,

so the Python packing code and the kernel read the same offsets and no index is typed by
hand twice.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum

import numpy as np

__all__ = ["Layout"]


class Layout:
    """Consecutive fields of one packed buffer (see the module docstring).

    Args:
        name: the IntEnum's name (for messages and reprs).
        fields: ``(NAME, width)`` pairs in buffer order; names upper case, widths >= 1.
    """

    def __init__(self, name: str, fields: Sequence[tuple[str, int]]) -> None:
        starts: dict[str, int] = {}
        self.widths: dict[str, int] = {}
        off = 0
        for field, width in fields:
            if field in starts or field == "SIZE":
                raise ValueError(f"layout {name}: duplicate or reserved field name {field!r}")
            if int(width) < 1:
                raise ValueError(f"layout {name}: field {field!r} has width {width} < 1")
            starts[field] = off
            self.widths[field] = int(width)
            off += int(width)
        self.name = name
        self.size = off
        self.at = IntEnum(name, {**starts, "SIZE": off})  # type: ignore[misc]
        self.offset: dict[str, int] = dict(starts)  # plain ints (enum lookups are slow)
        self._slices = {k: slice(v, v + self.widths[k]) for k, v in starts.items()}

    def slice(self, field: str) -> slice:
        """The buffer slice of ``field``."""
        return self._slices[field]

    def view(self, buf: np.ndarray, field: str) -> np.ndarray:
        """``buf[..., slice(field)]`` (a view: writes go to the buffer)."""
        return buf[..., self._slices[field]]

    def zeros(self, dtype: type = np.float64) -> np.ndarray:
        """A zeroed buffer of this layout."""
        return np.zeros(self.size, dtype=dtype)

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}[{self.widths[k]}]" for k in self.widths)
        return f"Layout({self.name}: {inner}; size {self.size})"
