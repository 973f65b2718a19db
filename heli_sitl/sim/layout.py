"""Named data of the compiled SITL: a structured record for Python, one flat array for the kernels.

A :class:`Record` declares named fields (scalars and arrays of float64). Python allocates it as a
structured numpy array and reads it by name (``rec["omega"]``, ``rec["e"]``); the compiled kernels
get the same memory as one flat array (float64 or int64) (:meth:`Record.flat`) and index it with the record's
offsets (``V.e``, compile-time constants), so no kernel takes a record type and no layout is
written twice.
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np


class Record:
    """A layout of fields of one type (float64 by default, or int64):
    ``Record("Vehicle", omega=1, e=(12,), work=(11, 40))``."""

    def __init__(self, name: str, kind: type = np.float64, **fields: int | tuple[int, ...]) -> None:
        self.name = name
        self.kind = kind
        spec, offsets, size = [], {}, 0
        for key, shape in fields.items():
            shape = (shape,) if isinstance(shape, int) else tuple(shape)
            n = int(np.prod(shape))
            spec.append((key, kind, shape) if shape != (1,) else (key, kind))
            offsets[key] = size
            size += n
        self.dtype = np.dtype(spec)
        self.size = size
        self.offsets: Any = namedtuple(name, list(fields))(**offsets)

    def new(self) -> np.ndarray:
        """A zeroed record (a structured array of one)."""
        return np.zeros(1, dtype=self.dtype)

    def flat(self, rec: np.ndarray) -> np.ndarray:
        """The record's memory as the kernels see it: one array of the record's type."""
        return rec.view(self.kind)
