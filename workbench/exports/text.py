"""Numbers as text that reads back exactly: the cells and rows every text writer uses."""
from __future__ import annotations

from typing import Iterable

import numpy as np

def num(value) -> str:
    """Shortest decimal text that reads back as exactly the same float64."""
    return repr(float(value))


def cells(column: np.ndarray) -> list[str]:
    """Text cells of one column: integers as integers, floats by :func:`num`, else str."""
    column = np.asarray(column)
    if np.issubdtype(column.dtype, np.integer):
        return [str(int(v)) for v in column]
    if np.issubdtype(column.dtype, np.floating):
        return [num(v) for v in column]
    return [str(v) for v in column]


def lines(columns: Iterable[np.ndarray], sep: str = " ") -> str:
    """Equal-length columns as text, one row per line, cells joined by ``sep``."""
    return "".join(sep.join(row) + "\n" for row in zip(*(cells(c) for c in columns)))


