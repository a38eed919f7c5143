/* The finish of ``cone`` (parallax/methods/_cone_trace.pyx): the exact in-cell step the distance
 * tracer's finish takes (_cell_step.h, one implementation for both), with the cone step as the
 * method's safe step.  Written in C for the reason _tile_sampling.h gives (it vectorises).
 */
#ifndef PARALLAX_CONE_FINISH_H
#define PARALLAX_CONE_FINISH_H

#include <math.h>
#include <stddef.h>

#include "parallax/methods/_tile_sampling.h" /* PARALLAX_NOINLINE, PARALLAX_RESTRICT */
#include "parallax/methods/_cell_step.h"     /* parallax_cell_step */


typedef struct {
    const float *texels; /* height map, row-major (th, tw) */
    int tw, th;
    int repeat;         /* 1: repeat addressing, 0: clamp */
    double tol_w;       /* the stopping tolerance in w units */
    double min_advance; /* the least advance, texture units */
} parallax_cone_finish_ctx;

/* One finish step for rays k < n, packed struct-of-arrays: t[k] and done[k] updated; dist_in[k] the
 * ray's cone step at its point. */
PARALLAX_NOINLINE static void parallax_cone_finish_pass(
    const parallax_cone_finish_ctx *c, int n, const double *PARALLAX_RESTRICT ou, const double *PARALLAX_RESTRICT ov,
    const double *PARALLAX_RESTRICT du, const double *PARALLAX_RESTRICT dv, const double *PARALLAX_RESTRICT dw,
    double *PARALLAX_RESTRICT t, const double *PARALLAX_RESTRICT dist_in, double *PARALLAX_RESTRICT done) {
    const float *texels = c->texels;
    const int tw = c->tw, th = c->th;
    const double tol_w = c->tol_w, min_advance = c->min_advance;
    if (c->repeat) {
        for (int k = 0; k < n; ++k)
            t[k] = parallax_cell_step(texels, tw, th, 1, tol_w, min_advance, ou[k], ov[k], du[k], dv[k], dw[k],
                                      parallax_reciprocal_speed(du[k] * tw), parallax_reciprocal_speed(dv[k] * th),
                                      parallax_reciprocal_speed(dw[k]), t[k], dist_in[k], &done[k]);
    } else {
        for (int k = 0; k < n; ++k)
            t[k] = parallax_cell_step(texels, tw, th, 0, tol_w, min_advance, ou[k], ov[k], du[k], dv[k], dw[k],
                                      parallax_reciprocal_speed(du[k] * tw), parallax_reciprocal_speed(dv[k] * th),
                                      parallax_reciprocal_speed(dw[k]), t[k], dist_in[k], &done[k]);
    }
}

#endif
