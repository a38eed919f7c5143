"""Unit view vectors that neither under- nor overflow (what the kernels' ``unit_view`` does).

``np.linalg.norm`` squares the components, so the finite vector ``[1e-200, 0, -1e-200]`` has norm
0 and ``[1e200, 0, -1e200]`` has norm inf.  :func:`unit_rows` takes the plain NumPy arithmetic
wherever it is safe (bit for bit the values it always gave) and, for the other rows only, divides
by the largest component first, so every finite non-zero vector has its direction.
"""

from __future__ import annotations

import numpy as np

__all__ = ["unit_rows", "unit_vector"]

#: Norms in this range come from squares that neither under- nor overflow.
_SAFE_LO, _SAFE_HI = 1e-140, 1e140


def unit_rows(v) -> tuple[np.ndarray, np.ndarray]:
    """``(unit, ok)`` for ``v`` (N, 3): each row divided by its norm, and whether the row had a
    direction (finite and non-zero; rows without one come back as zero vectors)."""
    v = np.asarray(v, dtype=np.float64)
    unit = np.zeros(v.shape, dtype=np.float64)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        n = np.linalg.norm(v, axis=-1)
    ok = (n >= _SAFE_LO) & (n <= _SAFE_HI)
    unit[ok] = v[ok] / n[ok, None]
    rest = ~ok & np.isfinite(v).all(axis=-1)
    if rest.any():
        w = v[rest]
        m = np.max(np.abs(w), axis=-1)
        good = m > 0
        ws = w[good] / m[good, None]
        idx = np.flatnonzero(rest)[good]
        unit[idx] = ws / np.linalg.norm(ws, axis=-1)[:, None]
        ok[idx] = True
    return unit, ok


def unit_vector(a) -> np.ndarray | None:
    """One 3-vector divided by its norm, or ``None`` without a direction (zero or non-finite).

    ``a / np.linalg.norm(a)`` where that is safe (the same bits as always), the largest component
    divided out first where it is not.
    """
    a = np.asarray(a, dtype=np.float64).reshape(3)
    if not np.isfinite(a).all():
        return None
    with np.errstate(over="ignore", under="ignore"):
        n = np.linalg.norm(a)
    if _SAFE_LO <= n <= _SAFE_HI:
        return a / n
    m = float(np.max(np.abs(a)))
    if not m > 0:
        return None
    a = a / m
    return a / np.linalg.norm(a)
