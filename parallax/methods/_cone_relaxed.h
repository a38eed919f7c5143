/* The passes of relaxed cone stepping (parallax/methods/_cone_trace.pyx, relaxed_cone.py): one step
 * for every ray of a packed pool, struct-of-arrays, written in C for the reason of
 * _tile_sampling.h: inside the Cython kernel gcc 12 does not vectorise the gathers, here (noinline,
 * restrict-qualified arrays) it does.  Heights come from the same inline samplers as the tile
 * sampler's, so they are the bilinear surface of bilinear_height, operation for operation.
 */
#ifndef PARALLAX_CONE_RELAXED_H
#define PARALLAX_CONE_RELAXED_H

#include "parallax/methods/_tile_sampling.h"

typedef struct {
    const float *texels; /* the height map, (th, tw) */
    int tw, th, repeat;
    const float *ratios; /* the cone map, (rh, rw) regions of `scale` cells, texels per unit w */
    int rw, scale;
    double inv_T; /* 1 / max(W, H): ratios to texture units per unit w */
    double least_w; /* the least descent of a step, in w */
} parallax_relaxed_ctx;

#if defined(__GNUC__) || defined(__clang__)
#define PARALLAX_RELAXED_INLINE inline __attribute__((always_inline))
#else
#define PARALLAX_RELAXED_INLINE inline
#endif

/* The ratio of the region holding (u, v), nearest (the Cython region_ratio's cell, operation for
 * operation): the region of the bilinear cell, wrapped for repeat, clamped and shifted by one for
 * clamp.  repeat and scaled are constants at every call (one loop each: no branch in the loop); the
 * region index is floor(i / scale) in doubles, exact for these integers (i < 2^31, scale <= 64), as
 * gcc does not vectorise an integer division. */
static PARALLAX_RELAXED_INLINE double parallax_relaxed_ratio(const float *ratios, int W, int H, int rw,
                                                             double inv_scale, const int repeat, const int scaled,
                                                             double u, double v) {
    int i, j;
    double x, y;
    if (repeat) {
        u = u - floor(u);
        v = v - floor(v);
        x = u * W - 0.5;
        y = v * H - 0.5;
        i = (int)floor(x);
        j = (int)floor(y);
        i = i < 0 ? W - 1 : i;
        j = j < 0 ? H - 1 : j;
        i = i > W - 1 ? W - 1 : i;
        j = j > H - 1 ? H - 1 : j;
    } else {
        u = u >= -1.0 ? u : -1.0;
        u = u <= 2.0 ? u : 2.0;
        v = v >= -1.0 ? v : -1.0;
        v = v <= 2.0 ? v : 2.0;
        x = u * W - 0.5;
        y = v * H - 0.5;
        i = (int)floor(x);
        j = (int)floor(y);
        i = i < -1 ? -1 : (i > W - 1 ? W - 1 : i);
        j = j < -1 ? -1 : (j > H - 1 ? H - 1 : j);
        i = i + 1;
        j = j + 1;
    }
    if (scaled) {
        i = (int)floor(i * inv_scale);
        j = (int)floor(j * inv_scale);
    }
    return ratios[j * rw + i];
}

/* The end of a relaxed cone step, shared by both forms of it: the ray at tk, above the surface by
 * ``above`` (texture units of w), with the cone step ``step`` and the parameters ``ex``, ``ey`` to its
 * cell's exits.  In the solid (above <= 0): solid = 1, its height into a_hi, t unchanged.  Else it
 * remembers its point (lo = tk, a_lo = above) and advances by the longer of the cone step and the
 * least step: to the cell's exit or its descent to the surface's height under the point
 * (idw = 1 / -dw > 0), whichever is first, and at least least_w of descent. */
static PARALLAX_RELAXED_INLINE void parallax_relaxed_advance(double tk, double above, double step, double ex, double ey,
                                                     double idw, double least_w, double *t, double *lo,
                                                     double *a_lo, double *a_hi, double *solid) {
    double low = ex < ey ? ex : ey;
    double down = above * idw;
    low = low < down ? low : down;
    double least = least_w * idw;
    low = low > least ? low : least;
    step = low > step ? low : step;
    int in_solid = above <= 0.0;
    *solid = in_solid ? 1.0 : 0.0;
    *a_hi = in_solid ? above : *a_hi;
    *lo = in_solid ? *lo : tk;
    *a_lo = in_solid ? *a_lo : above;
    *t = in_solid ? tk : tk + step;
}

/* One relaxed cone step for the n pooled rays at their parameters t (steps[k] counts the ray's
 * steps: the reads of a ray not yet in the solid): read h at the point (one
 * bilinear height fetch) and the region's ratio (one map fetch).  A ray at or below the surface
 * is in the solid: solid[k] = 1, its height above the surface (<= 0) into a_hi, t unchanged.  A ray
 * above it remembers its point (lo = t, a_lo = its height above the surface) and steps to the edge
 * of its relaxed cone, or by the least step when that is longer: to where the ray leaves its
 * height-map cell or descends to the surface's height under the point, whichever is first. */
static PARALLAX_RELAXED_INLINE void parallax_relaxed_one(
    const float *texels, int W, int H, const float *ratios, int rw, double inv_scale, double inv_T, double least_w,
    const int repeat, const int scaled, double ou, double ov, double dx, double dy, double dw, double ha, double iax,
    double iay, double idw, double *t, double *lo, double *a_lo, double *a_hi, double *solid, double *steps) {
    const double Wd = W, Hd = H;
    /* a ray found in the solid by an earlier pass may still sit in the pool (it is removed in
     * batches): it stays where it is, and its repeated read is not one of its steps */
    *steps += *solid > 0.5 ? 0.0 : 1.0;
    double tk = *t;
    double u = ou + dx * tk, v = ov + dy * tk, w = 1.0 + dw * tk;
    double h = repeat ? parallax_height_repeat(texels, W, H, u, v) : parallax_height_clamp(texels, W, H, u, v);
    double ratio = parallax_relaxed_ratio(ratios, W, H, rw, inv_scale, repeat, scaled, u, v) * inv_T;
    double above = w - h;
    double step = ratio * above / (ha - ratio * dw);
    /* the cell's exit: the fraction of a cell to the next edge ahead (in (0, 1]) times the ray's
     * parameter per cell (iax = 1 / |dx W|, infinite for dx = 0) */
    double x = u * Wd - 0.5, y = v * Hd - 0.5;
    double fx = dx > 0.0 ? floor(x) + 1.0 - x : x - (floor(-x) * -1.0 - 1.0);
    double fy = dy > 0.0 ? floor(y) + 1.0 - y : y - (floor(-y) * -1.0 - 1.0);
    parallax_relaxed_advance(tk, above, step, fx * iax, fy * iay, idw, least_w, t, lo, a_lo, a_hi, solid);
}

/* parallax_relaxed_one for repeat addressing and map_scale 1 (the defaults), with the reads and the
 * cell's exit from one set of cell coordinates: the texel indices and weights are those of
 * parallax_height_repeat (so the height is the same, bit for bit), the region is the bilinear cell
 * (i0, j0), and the exit's fraction of a cell comes from the same weights (1 - fx ahead along +x, fx
 * along -x, a whole cell on its left edge), where the general step recomputes them from the
 * unwrapped point (a few floors more per step). */
static PARALLAX_RELAXED_INLINE void parallax_relaxed_one_repeat(
    const float *texels, int W, int H, const float *ratios, double inv_T, double least_w, double ou, double ov,
    double dx, double dy, double dw, double ha, double iax, double iay, double idw, double *t, double *lo,
    double *a_lo, double *a_hi, double *solid, double *steps) {
    *steps += *solid > 0.5 ? 0.0 : 1.0;
    double tk = *t;
    double u = ou + dx * tk, v = ov + dy * tk, w = 1.0 + dw * tk;
    u = u - floor(u);
    v = v - floor(v);
    double x = u * W - 0.5, y = v * H - 0.5;
    double x0 = floor(x), y0 = floor(y);
    int i0 = (int)x0, j0 = (int)y0;
    i0 = i0 < 0 ? W - 1 : i0;
    j0 = j0 < 0 ? H - 1 : j0;
    int i1 = i0 + 1, j1 = j0 + 1;
    i1 = i1 >= W ? i1 - W : i1;
    j1 = j1 >= H ? j1 - H : j1;
    double fx = x - x0, fy = y - y0;
    double h00 = texels[j0 * W + i0];
    double h10 = texels[j0 * W + i1];
    double h01 = texels[j1 * W + i0];
    double h11 = texels[j1 * W + i1];
    double h = (h00 * (1.0 - fx) + h10 * fx) * (1.0 - fy) + (h01 * (1.0 - fx) + h11 * fx) * fy;
    double ratio = ratios[j0 * W + i0] * inv_T;
    double above = w - h;
    double step = ratio * above / (ha - ratio * dw);
    double cx = dx > 0.0 ? 1.0 - fx : (fx > 0.0 ? fx : 1.0);
    double cy = dy > 0.0 ? 1.0 - fy : (fy > 0.0 ? fy : 1.0);
    parallax_relaxed_advance(tk, above, step, cx * iax, cy * iay, idw, least_w, t, lo, a_lo, a_hi, solid);
}

PARALLAX_NOINLINE static void parallax_relaxed_pass(
    const parallax_relaxed_ctx *c, int n, const double *PARALLAX_RESTRICT ou, const double *PARALLAX_RESTRICT ov,
    const double *PARALLAX_RESTRICT dx, const double *PARALLAX_RESTRICT dy, const double *PARALLAX_RESTRICT dw,
    const double *PARALLAX_RESTRICT ha, const double *PARALLAX_RESTRICT iax, const double *PARALLAX_RESTRICT iay,
    const double *PARALLAX_RESTRICT idw, double *PARALLAX_RESTRICT t, double *PARALLAX_RESTRICT lo,
    double *PARALLAX_RESTRICT a_lo, double *PARALLAX_RESTRICT a_hi, double *PARALLAX_RESTRICT solid,
    double *PARALLAX_RESTRICT steps) {
    const float *texels = c->texels, *ratios = c->ratios;
    const int W = c->tw, H = c->th, rw = c->rw;
    const double inv_scale = 1.0 / c->scale, inv_T = c->inv_T, least_w = c->least_w;
#define PARALLAX_RELAXED_LOOP(REPEAT, SCALED)                                                                  \
    for (int k = 0; k < n; ++k)                                                                                \
        parallax_relaxed_one(texels, W, H, ratios, rw, inv_scale, inv_T, least_w, REPEAT, SCALED, ou[k], ov[k], \
                             dx[k], dy[k], dw[k], ha[k], iax[k], iay[k], idw[k], &t[k], &lo[k], &a_lo[k], &a_hi[k], \
                             &solid[k], &steps[k]);
    if (c->repeat) {
        if (c->scale > 1) {
            PARALLAX_RELAXED_LOOP(1, 1)
        } else {
            for (int k = 0; k < n; ++k)
                parallax_relaxed_one_repeat(texels, W, H, ratios, inv_T, least_w, ou[k], ov[k], dx[k], dy[k], dw[k],
                                            ha[k], iax[k], iay[k], idw[k], &t[k], &lo[k], &a_lo[k], &a_hi[k],
                                            &solid[k], &steps[k]);
        }
    } else {
        if (c->scale > 1) {
            PARALLAX_RELAXED_LOOP(0, 1)
        } else {
            PARALLAX_RELAXED_LOOP(0, 0)
        }
    }
#undef PARALLAX_RELAXED_LOOP
}

/* One bisection for the n pooled rays, each with its bracket [lo, hi] (lo free, hi in the solid)
 * and the heights above the surface at both ends: one height fetch at the midpoint, which replaces
 * the end on its side. */
PARALLAX_NOINLINE static void parallax_relaxed_bisect(
    const parallax_relaxed_ctx *c, int n, const double *PARALLAX_RESTRICT ou, const double *PARALLAX_RESTRICT ov,
    const double *PARALLAX_RESTRICT dx, const double *PARALLAX_RESTRICT dy, const double *PARALLAX_RESTRICT dw,
    double *PARALLAX_RESTRICT lo, double *PARALLAX_RESTRICT hi, double *PARALLAX_RESTRICT a_lo,
    double *PARALLAX_RESTRICT a_hi) {
    const float *texels = c->texels;
    const int W = c->tw, H = c->th, repeat = c->repeat;
    for (int k = 0; k < n; ++k) {
        double m = 0.5 * (lo[k] + hi[k]);
        double u = ou[k] + dx[k] * m, v = ov[k] + dy[k] * m, w = 1.0 + dw[k] * m;
        double h = repeat ? parallax_height_repeat(texels, W, H, u, v) : parallax_height_clamp(texels, W, H, u, v);
        double above = w - h;
        int in_solid = above <= 0.0;
        hi[k] = in_solid ? m : hi[k];
        a_hi[k] = in_solid ? above : a_hi[k];
        lo[k] = in_solid ? lo[k] : m;
        a_lo[k] = in_solid ? a_lo[k] : above;
    }
}

/* A ray's direction state from its unit view (x, y, z): the setup's and the caller's redo share it. */
static PARALLAX_RELAXED_INLINE void parallax_relaxed_start(double x, double y, double z, int W, int H, double depth,
                                                           double min_descent, double *dx, double *dy, double *dw,
                                                           double *ha, double *iax, double *iay, double *idw,
                                                           double *desc) {
    double descent = -z > min_descent ? -z : min_descent;
    double ax = fabs(x * W), ay = fabs(y * H);
    *dx = x;
    *dy = y;
    *dw = -descent / depth;
    *ha = sqrt(x * x + y * y);
    *iax = ax > 0.0 ? 1.0 / ax : INFINITY;
    *iay = ay > 0.0 ? 1.0 / ay : INFINITY;
    *idw = depth / descent;
    *desc = z < 0.0 ? 1.0 : 0.0;
}

/* The pool's start for rays r < count of a task (uv0, view: the task's first ray), in ray order: the
 * unit view (the fast path of unit_view in _ray_common.pxd, operation for operation; fast[r] = 0
 * where its squared norm is outside [1e-280, 1e280] or not finite, and the caller redoes that ray),
 * desc[r] = 1 when it descends, and the ray's state.  A loop of its own, so that the square roots
 * and divisions of the rays go in vectors (scalar, they were a sixth of the kernel's time). */
#define PARALLAX_RELAXED_SETUP(NAME, REAL)                                                                      \
    PARALLAX_NOINLINE static void NAME(                                                                         \
        int count, const REAL *PARALLAX_RESTRICT uv0, const REAL *PARALLAX_RESTRICT view, int W, int H,          \
        double depth, double min_descent, double *PARALLAX_RESTRICT ou, double *PARALLAX_RESTRICT ov,            \
        double *PARALLAX_RESTRICT dx, double *PARALLAX_RESTRICT dy, double *PARALLAX_RESTRICT dw,                \
        double *PARALLAX_RESTRICT ha, double *PARALLAX_RESTRICT iax, double *PARALLAX_RESTRICT iay,              \
        double *PARALLAX_RESTRICT idw, double *PARALLAX_RESTRICT fast, double *PARALLAX_RESTRICT desc) {        \
        for (int r = 0; r < count; ++r) {                                                                        \
            double vx = view[3 * r], vy = view[3 * r + 1], vz = view[3 * r + 2];                                 \
            double n2 = vx * vx + vy * vy + vz * vz;                                                             \
            fast[r] = (n2 >= 1e-280) & (n2 <= 1e280) ? 1.0 : 0.0;                                                \
            double inv = 1.0 / sqrt(n2);                                                                         \
            double x = vx * inv, y = vy * inv, z = vz * inv;                                                     \
            parallax_relaxed_start(x, y, z, W, H, depth, min_descent, &dx[r], &dy[r], &dw[r], &ha[r], &iax[r],   \
                                   &iay[r], &idw[r], &desc[r]);                                                  \
            ou[r] = uv0[2 * r];                                                                                  \
            ov[r] = uv0[2 * r + 1];                                                                              \
        }                                                                                                        \
    }

PARALLAX_RELAXED_SETUP(parallax_relaxed_setup_f32, float)
PARALLAX_RELAXED_SETUP(parallax_relaxed_setup_f64, double)

#endif
