/* One finish step of the distance tracer for the rays of a pool (parallax/methods/_distance_trace.pyx).
 *
 * A finish step, per ray: read the ray's map at its point (nearest: the voxel box holding it; the
 * box step, parallax_box_step), then take the exact in-cell step of _cell_step.h with it as the
 * map's safe step.
 *
 * Written in C for the reason _tile_sampling.h gives: inside the Cython tile kernel gcc 12 reports
 * "no vectype" and keeps this loop scalar; as a function of its own over restrict-qualified arrays,
 * with the helpers forced inline and one loop per addressing mode and map type (constant arguments
 * fold every branch), it vectorises with gathers.
 */
#ifndef PARALLAX_DISTANCE_FINISH_H
#define PARALLAX_DISTANCE_FINISH_H

#include <math.h>
#include <stddef.h>

#include "_tile_sampling.h" /* PARALLAX_NOINLINE, PARALLAX_RESTRICT */
#include "_cell_step.h"     /* parallax_cell_step: the exact in-cell step */

#if defined(__GNUC__) || defined(__clang__)
#define PARALLAX_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define PARALLAX_ALWAYS_INLINE inline
#endif

typedef struct {
    const float *texels; /* height map, row-major (th, tw) */
    int tw, th;
    int repeat;         /* 1: repeat addressing, 0: clamp */
    int mw, mh, md;     /* map voxels */
    double e_scale;     /* texture units per stored unit of map 0 (clamp: points outside the tile) */
    double tol_w;       /* the stopping tolerance in w units */
    double min_advance; /* the least advance, texture units */
} parallax_finish_ctx;

/* The safe step a nearest read of the ray's map gives at (u, v, w), texture units.  The read: the
 * voxel box holding the point; uint8 maps hold q and mean q^2 (read through a 32-bit load so that
 * a gather can do it; the map array carries 4 spare bytes).  With clamp addressing a point outside
 * the tile reads map 0.
 *
 * The step: a safe map's value L bounds the free distance of every ray (of the map's directions)
 * from *every* point of its box, so when L > 0 the box holds no solid and the ray may go to where
 * it leaves the box and then L further: exit + L, with exit the ray parameter to the box's
 * boundary.  (du, dv) give the direction's signs; ru, rv, rw are the reciprocals of the ray's speed
 * across voxels, 1 / |du * mw| and so on per unit t (1e300 along an axis the ray does not move
 * along; pool_speeds in _distance_trace.pyx), so no division is left in the step.  L = 0 gives 0
 * (the box may hold solid).  Outside the tile (clamp) the value is not a box's, and the step is L
 * alone. */
static PARALLAX_ALWAYS_INLINE double parallax_box_step(const void *map, const int u8, const int repeat, int mw,
                                                       int mh, int md, double e_scale, long long off, double scale,
                                                       double u, double v, double w, double du, double dv,
                                                       double ru, double rv, double rw) {
    int outside = (!repeat) & ((u < 0.0) | (u > 1.0) | (v < 0.0) | (v > 1.0));
    double uu = repeat ? u - floor(u) : u, vv = repeat ? v - floor(v) : v;
    double x = uu * mw, y = vv * mh, z = w * md;
    double mx = floor(x), my = floor(y), mz = floor(z);
    mx = mx >= 0.0 ? mx : 0.0; /* NaN lands on 0 */
    mx = mx <= mw - 1 ? mx : mw - 1;
    my = my >= 0.0 ? my : 0.0;
    my = my <= mh - 1 ? my : mh - 1;
    mz = mz >= 0.0 ? mz : 0.0;
    mz = mz <= md - 1 ? mz : md - 1;
    long long idx = (outside ? 0 : off) + ((long long)mz * mh + (long long)my) * mw + (long long)mx;
    double q;
    if (u8) {
        q = (double)(*(const unsigned int *)((const unsigned char *)map + idx) & 0xFFu);
        q = q * q;
    } else {
        q = ((const float *)map)[idx];
    }
    double L = q * (outside ? e_scale : scale);
    /* the exit of box (mx, my, mz): the nearest of its faces ahead (the ray descends) */
    double ex = (du > 0.0 ? mx + 1.0 - x : x - mx) * ru;
    double ey = (dv > 0.0 ? my + 1.0 - y : y - my) * rv;
    double ez = (z - mz) * rw;
    double ex_y = ex < ey ? ex : ey;
    double exit = ex_y < ez ? ex_y : ez;
    /* a point above the top layer (never reached: rays start at w = 1) or a non-finite one: no bonus */
    exit = (exit > 0.0) & (z <= md) ? exit : 0.0;
    return (L > 0.0) & !outside ? exit + L : L;
}

/* One finish step for rays k < n, packed struct-of-arrays: t[k] and done[k] updated (ru, rv, rw:
 * the rays' reciprocal speeds across voxels, as parallax_box_step takes them).  dist_in: the
 * map distances when the caller has read them (the textbook maps' trilinear reads), else NULL and
 * the map is read nearest here (uint8 when u8, else float; off[k] the ray's map offset, scale[k]
 * its scale). */
PARALLAX_NOINLINE static void parallax_finish_pass(
    const parallax_finish_ctx *c, const void *map, int u8, int n, const double *PARALLAX_RESTRICT ou,
    const double *PARALLAX_RESTRICT ov, const double *PARALLAX_RESTRICT du, const double *PARALLAX_RESTRICT dv,
    const double *PARALLAX_RESTRICT dw, const double *PARALLAX_RESTRICT ru, const double *PARALLAX_RESTRICT rv,
    const double *PARALLAX_RESTRICT rw, double *PARALLAX_RESTRICT t, const long long *PARALLAX_RESTRICT off,
    const double *PARALLAX_RESTRICT scale, const double *PARALLAX_RESTRICT dist_in, double *PARALLAX_RESTRICT done) {
    const float *texels = c->texels;
    const int tw = c->tw, th = c->th, mw = c->mw, mh = c->mh, md = c->md;
    const double e_scale = c->e_scale, tol_w = c->tol_w, min_advance = c->min_advance;
    /* a ray's speed across height cells from its speed across voxels (ru = 1 / |du * mw|) */
    const double cell_u = (double)mw / tw, cell_v = (double)mh / th;
#define PARALLAX_FINISH_LOOP(REPEAT, READ)                                                                 \
    for (int k = 0; k < n; ++k) {                                                                          \
        double d = READ;                                                                                   \
        t[k] = parallax_cell_step(texels, tw, th, REPEAT, tol_w, min_advance, ou[k], ov[k], du[k], dv[k], \
                                   dw[k], ru[k] * cell_u, rv[k] * cell_v, rw[k] * md, t[k], d, &done[k]);  \
    }
#define PARALLAX_NEAREST(U8, REPEAT)                                                                 \
    parallax_box_step(map, U8, REPEAT, mw, mh, md, e_scale, off[k], scale[k], ou[k] + t[k] * du[k],  \
                      ov[k] + t[k] * dv[k], 1.0 + t[k] * dw[k], du[k], dv[k], ru[k], rv[k], rw[k])
    if (dist_in != NULL) {
        if (c->repeat) {
            PARALLAX_FINISH_LOOP(1, dist_in[k])
        } else {
            PARALLAX_FINISH_LOOP(0, dist_in[k])
        }
    } else if (u8) {
        if (c->repeat) {
            PARALLAX_FINISH_LOOP(1, PARALLAX_NEAREST(1, 1))
        } else {
            PARALLAX_FINISH_LOOP(0, PARALLAX_NEAREST(1, 0))
        }
    } else {
        if (c->repeat) {
            PARALLAX_FINISH_LOOP(1, PARALLAX_NEAREST(0, 1))
        } else {
            PARALLAX_FINISH_LOOP(0, PARALLAX_NEAREST(0, 0))
        }
    }
#undef PARALLAX_NEAREST
#undef PARALLAX_FINISH_LOOP
}

#endif
