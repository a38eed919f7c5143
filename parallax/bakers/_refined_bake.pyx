# cython: language_level=3
"""Kernel of the refined-map bake: per-direction sweeps along digital lines (see ``refined.py``).

For one direction sample ``s`` every voxel of the tile lies on exactly one *digital line*: the voxels
``(i0 + dx[s, k], j0 + dy[s, k], k)``, ``k = D-1 .. 0``, where ``(dx, dy)[s, k]`` is the direction's
horizontal displacement from the top layer to layer ``k``, rounded to whole voxels.  Lines of one
direction are integer translates of each other, so they partition the voxels: the lines of one
direction run in parallel (``prange`` over rows of lines) with no two writing the same voxel, and
directions run one after another, so the result is identical for any thread count.

Per line, top to bottom, one pass:

* *reached*: a running maximum of ``F[m] - m * grow`` over the layers above (``F`` bounds the
  distance into the solid from below) compared with ``a_reach - k * grow``, i.e.
  ``F[m] <= a_reach + (m - k) * grow`` for every layer ``m > k``; O(1) per voxel;
* *hit*: for a reached voxel, the nearest layer ``m <= k`` whose ``L`` (a lower bound of the
  distance to the solid) is within ``a_hit + (k - m) * grow``; the stored distance is
  ``max(k - m - drop_slack, 0) * step`` (``step``: the line's length per layer);
* ``out[voxel] = min(out[voxel], distance)``: the minimum over the directions that reach it.

``L`` and ``F`` are given on the tile extended by ``pad`` voxels on each side in ``u`` and ``v``
(the height field's addressing decides what is there), so lines may start outside the tile.

``wrap`` (``repeat`` addressing, a relief too deep for a band): the lines run on the torus.  The
offsets are given modulo the tile (``0 <= dx < W``, ``0 <= dy < H``), the lines start in the tile
and every point of a line is taken modulo the tile: the lines of a direction still partition the
voxels (on the torus), and no index leaves ``[0, W) x [0, H)``.
"""

from cython.parallel cimport prange

import numpy as np


def sweep_directions(
    const float[:, :, ::1] L,
    const float[:, :, ::1] F,
    float[:, :, ::1] out,
    const int[:, ::1] dx,
    const int[:, ::1] dy,
    const double[::1] grow,
    const double[::1] a_reach,
    const double[::1] a_hit,
    const double[::1] step,
    int s_begin,
    int s_end,
    int pad,
    int reach_self,
    double drop_slack,
    int num_threads,
    bint wrap=False,
):
    """Fold directions ``s_begin .. s_end - 1`` into ``out`` (D, H, W), a running minimum.

    ``reach_self = 1`` includes the voxel's own layer in the reached test (the textbook map: the
    voxel itself must be free).  A voxel with no hit found down to layer 0 gets
    ``(k + 0.5) * step`` (the floor ``w = 0``).
    """
    cdef int D = out.shape[0]
    cdef int H = out.shape[1]
    cdef int W = out.shape[2]
    cdef int s, k, m, i0, j0, pi, pj, qi, qj, ilo, ihi, jlo, jhi, found
    cdef double M, g, thr, T, rdz, ar, ah, sl, NEG = -1e300
    if pad < 0 or L.shape[0] != D or F.shape[0] != D or L.shape[1] != H + 2 * pad or L.shape[2] != W + 2 * pad:
        raise ValueError("sweep_directions: L, F must be (D, H + 2 pad, W + 2 pad)")
    if F.shape[1] != L.shape[1] or F.shape[2] != L.shape[2] or dx.shape[1] != D or dy.shape[1] != D:
        raise ValueError("sweep_directions: inconsistent shapes")
    if dx.shape[0] != dy.shape[0] or not (0 <= s_begin <= s_end <= dx.shape[0]):
        raise ValueError("sweep_directions: directions out of range")
    if (grow.shape[0] < s_end or a_reach.shape[0] < s_end or a_hit.shape[0] < s_end
            or step.shape[0] < s_end):
        raise ValueError("sweep_directions: per-direction arrays too short")
    for s in range(s_begin, s_end):
        ilo = 0
        ihi = W
        jlo = 0
        jhi = H
        for k in range(D):
            if wrap:
                if dx[s, k] < 0 or dx[s, k] >= W or dy[s, k] < 0 or dy[s, k] >= H:
                    raise ValueError("sweep_directions: wrapped offsets must lie in [0, W) x [0, H)")
                continue
            if dx[s, k] > pad or -dx[s, k] > pad or dy[s, k] > pad or -dy[s, k] > pad:
                raise ValueError("sweep_directions: a line leaves the padded domain")
            ilo = min(ilo, -dx[s, k])
            ihi = max(ihi, W - dx[s, k])
            jlo = min(jlo, -dy[s, k])
            jhi = max(jhi, H - dy[s, k])
        rdz = grow[s]
        ar = a_reach[s]
        ah = a_hit[s]
        sl = step[s]
        for j0 in prange(jlo, jhi, nogil=True, num_threads=num_threads, schedule="static"):
            for i0 in range(ilo, ihi):
                M = NEG
                for k in range(D - 1, -1, -1):
                    pi = i0 + dx[s, k]
                    pj = j0 + dy[s, k]
                    if wrap:  # i0 < W and dx < W: one subtraction wraps
                        if pi >= W:
                            pi = pi - W
                        if pj >= H:
                            pj = pj - H
                    if reach_self:
                        g = F[k, pj + pad, pi + pad] - k * rdz
                        if g > M:
                            M = g
                    if M <= ar - k * rdz and pi >= 0 and pi < W and pj >= 0 and pj < H:
                        found = 0
                        m = k
                        while m >= 0:
                            thr = ah + (k - m) * rdz
                            qi = i0 + dx[s, m]
                            qj = j0 + dy[s, m]
                            if wrap:
                                if qi >= W:
                                    qi = qi - W
                                if qj >= H:
                                    qj = qj - H
                            if L[m, qj + pad, qi + pad] <= thr:
                                found = 1
                                break
                            m = m - 1
                        if found:
                            T = (k - m - drop_slack) * sl
                            if T < 0.0:
                                T = 0.0
                        else:
                            T = (k + 0.5) * sl
                        if T < out[k, pj, pi]:
                            out[k, pj, pi] = <float>T
                    if not reach_self:
                        g = F[k, pj + pad, pi + pad] - k * rdz
                        if g > M:
                            M = g
