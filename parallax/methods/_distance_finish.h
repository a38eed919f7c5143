/* One finish step of the distance tracer for the rays of a pool (parallax/methods/_distance_trace.pyx).
 *
 * A finish step, per ray: read the ray's map at its point (nearest: the voxel box holding it; the
 * box step, parallax_box_step_f32), then take the exact in-cell step of _cell_step.h with it as the
 * map's safe step; both in single precision, in the local coordinates _cell_step.h describes.
 * parallax_box_step, the box step in double, is the map phase's (its scalar loop, steps_general).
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

/* The finish in single precision (parallax_cell_step_f32, whose comment says why it holds), for rays
 * k < n in the local coordinates that step takes: xi, yi the integer texel-centre cell where the
 * ray's finish began, xf, yf its point in that cell, w0 its w there; a, b its speed in texels per
 * unit t, dw in w per unit t; ru, rv, rw its reciprocal speeds across voxels (pool_speeds); t
 * counted from the start of the finish.  dist_in: the textbook maps' trilinear reads (texture
 * units), else NULL and the map is read nearest here (parallax_box_step_f32). */
typedef struct {
    const float *texels; /* height map, row-major (th, tw) */
    int tw, th;
    int repeat;          /* 1: repeat addressing, 0: clamp */
    int mw, mh, md;      /* map voxels */
    float e_scale;       /* texture units per stored unit of map 0 (clamp: points outside the tile) */
    float tol_w;         /* the stopping tolerance in w units */
    float min_advance;   /* the least advance, texture units */
} parallax_finish32_ctx;

/* parallax_box_step at the point (x, y) in texel-centre space (absolute: the voxel's box is a
 * coarse thing, and float's 1e-4 texel there moves the box exit by as much, which the map's value,
 * a bound that holds 1e-4 texel outside its box less 1e-4, absorbs), w, in single precision. */
static PARALLAX_ALWAYS_INLINE float parallax_box_step_f32(const void *map, const int u8, const int repeat, int tw,
                                                          int th, int mw, int mh, int md, float e_scale,
                                                          long long off, float scale, float x, float y, float w,
                                                          float a, float b, float ru, float rv, float rw) {
    const float Mw = (float)mw, Mh = (float)mh;
    float xv = (x + 0.5f) * (Mw / (float)tw), yv = (y + 0.5f) * (Mh / (float)th);
    int outside = (!repeat) & ((xv < 0.0f) | (xv > Mw) | (yv < 0.0f) | (yv > Mh));
    if (repeat) {
        xv = xv - Mw * floorf(xv * (1.0f / Mw));
        yv = yv - Mh * floorf(yv * (1.0f / Mh));
    }
    float z = w * (float)md;
    float mx = floorf(xv), my = floorf(yv), mz = floorf(z);
    mx = mx >= 0.0f ? mx : 0.0f; /* NaN lands on 0 */
    mx = mx <= mw - 1 ? mx : (float)(mw - 1);
    my = my >= 0.0f ? my : 0.0f;
    my = my <= mh - 1 ? my : (float)(mh - 1);
    mz = mz >= 0.0f ? mz : 0.0f;
    mz = mz <= md - 1 ? mz : (float)(md - 1);
    long long idx = (outside ? 0 : off) + ((long long)((int)mz * mh + (int)my)) * mw + (long long)(int)mx;
    float q;
    if (u8) {
        q = (float)(*(const unsigned int *)((const unsigned char *)map + idx) & 0xFFu);
        q = q * q;
    } else {
        q = ((const float *)map)[idx];
    }
    float L = q * (outside ? e_scale : scale);
    float ex = (a > 0.0f ? mx + 1.0f - xv : xv - mx) * ru;
    float ey = (b > 0.0f ? my + 1.0f - yv : yv - my) * rv;
    float ez = (z - mz) * rw;
    float ex_y = ex < ey ? ex : ey;
    float exit = ex_y < ez ? ex_y : ez;
    exit = (exit > 0.0f) & (z <= (float)md) ? exit : 0.0f;
    return (L > 0.0f) & !outside ? exit + L : L;
}

/* One finish step for rays k < n, packed struct-of-arrays: t[k] and done[k] updated. */
PARALLAX_NOINLINE static void parallax_finish_pass_f32(
    const parallax_finish32_ctx *c, const void *map, int u8, int n, const float *PARALLAX_RESTRICT xi,
    const float *PARALLAX_RESTRICT yi, const float *PARALLAX_RESTRICT xf, const float *PARALLAX_RESTRICT yf,
    const float *PARALLAX_RESTRICT w0, const float *PARALLAX_RESTRICT a, const float *PARALLAX_RESTRICT b,
    const float *PARALLAX_RESTRICT dw, const float *PARALLAX_RESTRICT ru, const float *PARALLAX_RESTRICT rv,
    const float *PARALLAX_RESTRICT rw, float *PARALLAX_RESTRICT t, const long long *PARALLAX_RESTRICT off,
    const float *PARALLAX_RESTRICT scale, const float *PARALLAX_RESTRICT dist_in, float *PARALLAX_RESTRICT done) {
    const float *texels = c->texels;
    const int tw = c->tw, th = c->th, mw = c->mw, mh = c->mh, md = c->md;
    const float e_scale = c->e_scale, tol_w = c->tol_w, min_advance = c->min_advance;
    /* a ray's reciprocal speed across height cells from its speed across voxels (ru = 1 / |du mw|) */
    const float cell_u = (float)mw / (float)tw, cell_v = (float)mh / (float)th, cell_w = (float)md;
#define PARALLAX_FINISH32_LOOP(REPEAT, READ)                                                                     \
    for (int k = 0; k < n; ++k) {                                                                                \
        float d = READ;                                                                                          \
        parallax_cell_f32 cell = parallax_cell_fetch_f32(texels, tw, th, REPEAT, xi[k], yi[k], xf[k], yf[k],    \
                                                         a[k], b[k], t[k]);                                      \
        t[k] = parallax_cell_solve_f32(cell.h00, cell.h10, cell.h01, cell.h11, cell.fx, cell.fy, tol_w,          \
                                       min_advance, w0[k], a[k], b[k], dw[k], ru[k] * cell_u, rv[k] * cell_v,    \
                                       rw[k] * cell_w, t[k], d, &done[k]);                                       \
    }
#define PARALLAX_NEAREST32(U8, REPEAT)                                                                        \
    parallax_box_step_f32(map, U8, REPEAT, tw, th, mw, mh, md, e_scale, off[k], scale[k],                     \
                          xi[k] + (xf[k] + t[k] * a[k]), yi[k] + (yf[k] + t[k] * b[k]), w0[k] + t[k] * dw[k], \
                          a[k], b[k], ru[k], rv[k], rw[k])
    if (dist_in != NULL) {
        if (c->repeat) {
            PARALLAX_FINISH32_LOOP(1, dist_in[k])
        } else {
            PARALLAX_FINISH32_LOOP(0, dist_in[k])
        }
    } else if (u8) {
        if (c->repeat) {
            PARALLAX_FINISH32_LOOP(1, PARALLAX_NEAREST32(1, 1))
        } else {
            PARALLAX_FINISH32_LOOP(0, PARALLAX_NEAREST32(1, 0))
        }
    } else {
        if (c->repeat) {
            PARALLAX_FINISH32_LOOP(1, PARALLAX_NEAREST32(0, 1))
        } else {
            PARALLAX_FINISH32_LOOP(0, PARALLAX_NEAREST32(0, 0))
        }
    }
#undef PARALLAX_NEAREST32
#undef PARALLAX_FINISH32_LOOP
}

#endif
