/* The finish of ``cone`` (parallax/methods/_cone_trace.pyx): the exact in-cell step the distance
 * tracer's finish takes (_cell_step.h, one implementation for both), with the cone step as the
 * method's safe step.  Written in C for the reason _tile_sampling.h gives (it vectorises).
 */
#ifndef PARALLAX_CONE_FINISH_H
#define PARALLAX_CONE_FINISH_H

#include <math.h>
#include <stddef.h>

#include "parallax/methods/_tile_sampling.h" /* PARALLAX_NOINLINE, PARALLAX_RESTRICT */
#include "parallax/methods/_cell_step.h"     /* parallax_cell_fetch_f32, parallax_cell_solve_f32 */


typedef struct {
    const float *texels; /* height map, row-major (th, tw) */
    int tw, th;
    int repeat;         /* 1: repeat addressing, 0: clamp */
    double tol_w;       /* the stopping tolerance in w units */
    double min_advance; /* the least advance, texture units */
} parallax_cone_finish_ctx;

/* One finish step for rays k < n, packed struct-of-arrays: t[k] and done[k] updated; dist_in[k] the
 * ray's cone step at its point.  The cone tracer keeps its rays in double; each step re-bases the
 * ray at its point (the integer texel-centre cell apart from its place in it, _cell_step.h), so
 * that the single-precision step, counted from there, is exact to a float spacing of one cell. */
PARALLAX_NOINLINE static void parallax_cone_finish_pass(
    const parallax_cone_finish_ctx *c, int n, const double *PARALLAX_RESTRICT ou, const double *PARALLAX_RESTRICT ov,
    const double *PARALLAX_RESTRICT du, const double *PARALLAX_RESTRICT dv, const double *PARALLAX_RESTRICT dw,
    double *PARALLAX_RESTRICT t, const double *PARALLAX_RESTRICT dist_in, double *PARALLAX_RESTRICT done) {
    const float *texels = c->texels;
    const int tw = c->tw, th = c->th;
    const float tol_w = (float)c->tol_w, min_advance = (float)c->min_advance;
    const double W = tw, H = th;
#define PARALLAX_CONE_FINISH_LOOP(REPEAT)                                                                         \
    for (int k = 0; k < n; ++k) {                                                                                 \
        double u = ou[k] + t[k] * du[k], v = ov[k] + t[k] * dv[k];                                                \
        u = REPEAT ? u - floor(u) : u;                                                                            \
        v = REPEAT ? v - floor(v) : v;                                                                            \
        double x = u * W - 0.5, y = v * H - 0.5, xi = floor(x), yi = floor(y);                                    \
        float a = (float)(du[k] * W), b = (float)(dv[k] * H), dwk = (float)dw[k];                                 \
        float gx, gy; /* the cell's indices: cone takes no block step */                                          \
        parallax_cell_f32 cell = parallax_cell_fetch_f32(texels, tw, th, REPEAT, (float)xi, (float)yi,            \
                                                         (float)(x - xi), (float)(y - yi), a, b, 0.0f, &gx, &gy); \
        float d;                                                                                                  \
        float step = parallax_cell_solve_f32(cell.h00, cell.h10, cell.h01, cell.h11, cell.fx, cell.fy, tol_w,     \
                                             min_advance, (float)(1.0 + t[k] * dw[k]), a, b, dwk,                  \
                                             fabsf(a) > 1e-30f ? 1.0f / fabsf(a) : 1e30f,                         \
                                             fabsf(b) > 1e-30f ? 1.0f / fabsf(b) : 1e30f,                         \
                                             fabsf(dwk) > 1e-30f ? 1.0f / fabsf(dwk) : 1e30f, 0.0f,                \
                                             (float)dist_in[k], &d);                                              \
        t[k] = t[k] + step;                                                                                       \
        done[k] = d;                                                                                              \
    }
    if (c->repeat) {
        PARALLAX_CONE_FINISH_LOOP(1)
    } else {
        PARALLAX_CONE_FINISH_LOOP(0)
    }
#undef PARALLAX_CONE_FINISH_LOOP
}

#endif
