/* The passes of the distance tracer over the rays of a pool (parallax/methods/_distance_trace.pyx):
 * the tile set-up, the map steps and the finish steps.
 *
 * A finish step, per ray: read the ray's map at its point (nearest: the voxel box holding it; the
 * box step, parallax_box_step_f32) and its height cell's block maximum (the block step,
 * parallax_block_step_f32), then take the exact in-cell step of _cell_step.h with the longer of the
 * two as the safe step; and the map phase's step, the box step alone.  All in single precision, in
 * coordinates local to the ray's entry point (below).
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
#include "_cell_step.h"     /* parallax_cell_fetch_f32, parallax_cell_solve_f32: the exact in-cell step */

#if defined(__GNUC__) || defined(__clang__)
#define PARALLAX_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define PARALLAX_ALWAYS_INLINE inline
#endif

/* The tracer's state in single precision, for the map steps and the finish alike, struct of arrays
 * (Pool in _distance_trace.pyx): xi, yi the integer texel-centre cell of the ray's entry point
 * (wrapped into the first tile with repeat), xf, yf the entry point in that cell; a, b the ray's
 * speed in texels per unit t along x and y, dw in w per unit t (w = 1 + t dw); ru, rv, rw its
 * reciprocal speeds across voxels (1 / |du mw| and so on, 1e30 along an axis it does not move
 * along); t the ray parameter (texture units along the ray); off, scale the ray's map.  The
 * point is (xi + xf + t a, yi + yf + t b, 1 + t dw): with the entry point's integer part kept
 * apart, every float is small, and rounding moves the point by a few float spacings of the
 * distance travelled (parallax_cell_fetch_f32, _cell_step.h). */
typedef struct {
    const float *texels; /* height map, row-major (th, tw) */
    int tw, th;
    int repeat;          /* 1: repeat addressing, 0: clamp */
    int mw, mh, md;      /* map voxels */
    float e_scale;       /* texture units per stored unit of map 0 (clamp: points outside the tile) */
    float tol_w;         /* the finish's stopping tolerance in w units */
    float min_advance;   /* the finish's least advance, texture units */
    const float *block_max; /* the finish's block maxima (parallax_block_step_f32), row-major, bw a row */
    int bw, block_shift;     /* blocks of 2^block_shift x 2^block_shift height cells */
    float cells_x, cells_y;  /* height cells a side: the texels with repeat, one fewer with clamp */
} parallax_trace32_ctx;

/* The stored value at idx: uint8 maps hold q and mean q^2 (read as the low byte of a 32-bit load, so
 * that a gather can do it; the map array carries 4 spare bytes). */
static PARALLAX_ALWAYS_INLINE float parallax_map_value(const void *map, const int u8, long long idx) {
    if (u8) {
        float q = (float)(*(const unsigned int *)((const unsigned char *)map + idx) & 0xFFu);
        return q * q;
    }
    return ((const float *)map)[idx];
}

/* Whether the point (x, y) (texel-centre space) is outside the tile [0, 1]^2, with clamp addressing:
 * there every map reads map 0 (the clamped box distances stay safe there, a refined map's bound
 * does not). */
static PARALLAX_ALWAYS_INLINE int parallax_outside(const int repeat, int tw, int th, float x, float y) {
    float u = (x + 0.5f) / (float)tw, v = (y + 0.5f) / (float)th;
    return (!repeat) & ((u < 0.0f) | (u > 1.0f) | (v < 0.0f) | (v > 1.0f));
}

/* The box step at the point (x, y) of texel-centre space, w, the ray at t: the safe step (texture
 * units) a nearest read of the ray's map gives.  The read: the voxel box holding the point.  A
 * safe map's value L bounds the free distance of every ray (of the map's directions) from *every*
 * point of its box, so when L > 0 the box holds no solid and the ray may go to where it leaves the
 * box and then L further: exit + L, with exit the ray parameter to the box's boundary (a, b give
 * the direction's signs; ru, rv, rw are the reciprocals of the ray's speed across voxels, so no
 * division is left here).  L = 0 gives 0 (the box may hold solid).  Outside the tile (clamp) the
 * value is map 0's, not a box's, and the step is L alone.
 * L is first lowered by (1 + t) 2^-20 texture units, a few float spacings of the point's
 * coordinates anywhere along the ray: the point computed may lie that far from the true one, and
 * a safe map's value at a box holds within that distance of it less that distance (E is
 * 1-Lipschitz), so the step stays safe; on a 1024-texel map the margin is 1e-3 texel. */
static PARALLAX_ALWAYS_INLINE float parallax_box_step_f32(const void *map, const int u8, const int repeat, int tw,
                                                          int th, int mw, int mh, int md, float e_scale,
                                                          long long off, float scale, float x, float y, float w,
                                                          float t, float a, float b, float ru, float rv, float rw) {
    const float Mw = (float)mw, Mh = (float)mh;
    float xv = (x + 0.5f) * (Mw / (float)tw), yv = (y + 0.5f) * (Mh / (float)th);
    int outside = parallax_outside(repeat, tw, th, x, y);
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
    float L = parallax_map_value(map, u8, idx) * (outside ? e_scale : scale);
    L = L - (1.0f + t) * 9.5367431640625e-07f; /* 2^-20 */
    L = L > 0.0f ? L : 0.0f;
    float ex = (a > 0.0f ? mx + 1.0f - xv : xv - mx) * ru;
    float ey = (b > 0.0f ? my + 1.0f - yv : yv - my) * rv;
    float ez = (z - mz) * rw;
    float ex_y = ex < ey ? ex : ey;
    float exit = ex_y < ez ? ex_y : ez;
    /* a point above the top layer (never reached: rays start at w = 1) or a non-finite one: no bonus */
    exit = (exit > 0.0f) & (z <= (float)md) ? exit : 0.0f;
    return (L > 0.0f) & !outside ? exit + L : L;
}

/* The block step: the safe step that a block's maximum height gives, where the map's box step
 * gives little (near the surface, where a voxel's box touches the relief and reads 0).  Blocks of
 * B = 2^block_shift height cells (texel-centre space, cells [i, i + 1]) tile the cells from 0; the
 * last one in a row or column may be narrower.  Over a block the bilinear surface is at most the
 * largest of the texels at its corners and inside (a bilinear patch is extremal at its corners), so
 * a ray above that height stays free until it leaves the block or descends to it: the step is the
 * smaller of the two (0 when the ray is not above it).  (gx, gy) is the ray's height cell and (fx,
 * fy) its place in it, as parallax_cell_fetch_f32 gives them (the cell ahead on a boundary); rcu,
 * rcv, rcw the ray's reciprocal speeds across height cells and in w.  With clamp, cells outside the
 * tile's (left of the first texel centre or right of the last) get no block step.  The point's
 * place in its block is taken from the cell's offset in the block, a small integer, so its float
 * rounding is that of fx. */
static PARALLAX_ALWAYS_INLINE float parallax_block_step_f32(const float *block_max, int bw, float side,
                                                            float inv_side, float cells_x, float cells_y, float gx,
                                                            float gy, float fx, float fy, float w, float a, float b,
                                                            float rcu, float rcv, float rcw) {
    /* clamped into the cells; a point outside them (clamp addressing) takes no block step, below */
    float cx = gx >= 0.0f ? (gx <= cells_x - 1.0f ? gx : cells_x - 1.0f) : 0.0f;
    float cy = gy >= 0.0f ? (gy <= cells_y - 1.0f ? gy : cells_y - 1.0f) : 0.0f;
    /* integers below 2^24 and a power of two: exact in float */
    float bx = floorf(cx * inv_side), by = floorf(cy * inv_side);
    float x0 = bx * side, y0 = by * side;
    float ext_x = cells_x - x0 < side ? cells_x - x0 : side; /* the block's width in cells */
    float ext_y = cells_y - y0 < side ? cells_y - y0 : side;
    float px = (cx - x0) + fx, py = (cy - y0) + fy; /* the point's place in its block, cells */
    float ex = (a > 0.0f ? ext_x - px : (a < 0.0f ? px : INFINITY)) * rcu;
    float ey = (b > 0.0f ? ext_y - py : (b < 0.0f ? py : INFINITY)) * rcv;
    float hb = block_max[(int)by * bw + (int)bx];
    float down = (w - hb) * rcw;
    float step = ex < ey ? ex : ey;
    step = step < down ? step : down;
    return (cx == gx) & (cy == gy) & (w > hb) ? step : 0.0f;
}

/* A textbook map's trilinear read at (x, y) (texel-centre space of the height map), w: texture units.
 * Voxel centres at (i + 1/2) / mw in u; with repeat u wraps (and the blend across the seam),
 * with clamp the coordinates clamp to the outer centres; w clamps to the outer layers. */
static PARALLAX_ALWAYS_INLINE float parallax_trilinear_f32(const void *map, const int u8, const int repeat, int tw,
                                                           int th, int mw, int mh, int md, float e_scale,
                                                           long long off, float scale, float x, float y,
                                                           float w) {
    const float Mw = (float)mw, Mh = (float)mh;
    int outside = parallax_outside(repeat, tw, th, x, y);
    float xv = (x + 0.5f) * (Mw / (float)tw), yv = (y + 0.5f) * (Mh / (float)th);
    if (repeat) {
        xv = xv - Mw * floorf(xv * (1.0f / Mw));
        yv = yv - Mh * floorf(yv * (1.0f / Mh));
    }
    xv = xv - 0.5f;
    yv = yv - 0.5f;
    float zv = w * (float)md - 0.5f;
    /* every clamp as "not (x >= lo)", so that NaN lands on the bound too */
    if (!repeat) {
        xv = xv >= 0.0f ? (xv <= Mw - 1.0f ? xv : Mw - 1.0f) : 0.0f;
        yv = yv >= 0.0f ? (yv <= Mh - 1.0f ? yv : Mh - 1.0f) : 0.0f;
    } else {
        xv = xv >= -1.0f ? (xv <= Mw ? xv : Mw) : -1.0f;
        yv = yv >= -1.0f ? (yv <= Mh ? yv : Mh) : -1.0f;
    }
    zv = zv >= 0.0f ? (zv <= (float)(md - 1) ? zv : (float)(md - 1)) : 0.0f;
    float x0 = floorf(xv), y0 = floorf(yv), z0 = floorf(zv);
    float fx = xv - x0, fy = yv - y0, fz = zv - z0;
    int i0 = (int)x0, j0 = (int)y0, k0 = (int)z0, i1, j1;
    if (repeat) {
        /* after the wrap the left / top index is -1 .. W - 1 (W at most through rounding) */
        i0 = i0 < 0 ? mw - 1 : (i0 >= mw ? i0 - mw : i0);
        j0 = j0 < 0 ? mh - 1 : (j0 >= mh ? j0 - mh : j0);
        i1 = i0 + 1 < mw ? i0 + 1 : 0;
        j1 = j0 + 1 < mh ? j0 + 1 : 0;
    } else {
        i1 = i0 + 1 < mw ? i0 + 1 : mw - 1;
        j1 = j0 + 1 < mh ? j0 + 1 : mh - 1;
    }
    int k1 = k0 + 1 < md ? k0 + 1 : md - 1;
    long long base = outside ? 0 : off, plane = (long long)mw * mh;
    long long p0 = base + k0 * plane, p1 = base + k1 * plane, r0 = (long long)j0 * mw, r1 = (long long)j1 * mw;
    float c00 = parallax_map_value(map, u8, p0 + r0 + i0) * (1.0f - fx) + parallax_map_value(map, u8, p0 + r0 + i1) * fx;
    float c10 = parallax_map_value(map, u8, p0 + r1 + i0) * (1.0f - fx) + parallax_map_value(map, u8, p0 + r1 + i1) * fx;
    float c01 = parallax_map_value(map, u8, p1 + r0 + i0) * (1.0f - fx) + parallax_map_value(map, u8, p1 + r0 + i1) * fx;
    float c11 = parallax_map_value(map, u8, p1 + r1 + i0) * (1.0f - fx) + parallax_map_value(map, u8, p1 + r1 + i1) * fx;
    float c0 = c00 * (1.0f - fy) + c10 * fy, c1 = c01 * (1.0f - fy) + c11 * fy;
    return (c0 * (1.0f - fz) + c1 * fz) * (outside ? e_scale : scale);
}

/* The map's step at ray k's point: the box step (safe maps, read nearest) or the textbook map's
 * trilinear distance (TRI). */
#define PARALLAX_MAP_STEP(U8, REPEAT, TRI)                                                                         \
    (TRI ? parallax_trilinear_f32(map, U8, REPEAT, tw, th, mw, mh, md, e_scale, off[k], scale[k],                 \
                                  xi[k] + (xf[k] + t[k] * a[k]), yi[k] + (yf[k] + t[k] * b[k]), 1.0f + t[k] * dw[k]) \
         : parallax_box_step_f32(map, U8, REPEAT, tw, th, mw, mh, md, e_scale, off[k], scale[k],                  \
                                 xi[k] + (xf[k] + t[k] * a[k]), yi[k] + (yf[k] + t[k] * b[k]), 1.0f + t[k] * dw[k], \
                                 t[k], a[k], b[k], ru[k], rv[k], rw[k]))

/* Every loop below in its eight forms (map storage, addressing, read), each with constant flags so
 * that the branches fold and the loop vectorises. */
#define PARALLAX_EIGHT_WAYS(LOOP)                           \
    if (trilinear) {                                        \
        if (u8) {                                           \
            if (c->repeat) LOOP(1, 1, 1) else LOOP(1, 0, 1) \
        } else {                                            \
            if (c->repeat) LOOP(0, 1, 1) else LOOP(0, 0, 1) \
        }                                                   \
    } else {                                                \
        if (u8) {                                           \
            if (c->repeat) LOOP(1, 1, 0) else LOOP(1, 0, 0) \
        } else {                                            \
            if (c->repeat) LOOP(0, 1, 0) else LOOP(0, 0, 0) \
        }                                                   \
    }

#define PARALLAX_STATE_ARGS                                                                                     \
    const float *PARALLAX_RESTRICT xi, const float *PARALLAX_RESTRICT yi, const float *PARALLAX_RESTRICT xf,    \
        const float *PARALLAX_RESTRICT yf, const float *PARALLAX_RESTRICT a, const float *PARALLAX_RESTRICT b,  \
        const float *PARALLAX_RESTRICT dw, const float *PARALLAX_RESTRICT ru, const float *PARALLAX_RESTRICT rv, \
        const float *PARALLAX_RESTRICT rw, float *PARALLAX_RESTRICT t, const long long *PARALLAX_RESTRICT off,  \
        const float *PARALLAX_RESTRICT scale

/* One map step for rays k < n: t[k] += step, dstep[k] = step (0: the ray would not move again). */
PARALLAX_NOINLINE static void parallax_map_pass_f32(const parallax_trace32_ctx *c, const void *map, int u8,
                                                    int trilinear, int n, PARALLAX_STATE_ARGS,
                                                    float *PARALLAX_RESTRICT dstep) {
    const int tw = c->tw, th = c->th, mw = c->mw, mh = c->mh, md = c->md;
    const float e_scale = c->e_scale;
#define PARALLAX_MAP_LOOP(U8, REPEAT, TRI)                \
    {                                                     \
        for (int k = 0; k < n; ++k) {                     \
            float d = PARALLAX_MAP_STEP(U8, REPEAT, TRI); \
            t[k] = t[k] + d;                              \
            dstep[k] = d;                                 \
        }                                                 \
    }
    PARALLAX_EIGHT_WAYS(PARALLAX_MAP_LOOP)
#undef PARALLAX_MAP_LOOP
}

/* One finish step for rays k < n: the map's step, then the exact in-cell step with it as the safe
 * step (_cell_step.h); t[k] and done[k] updated. */
PARALLAX_NOINLINE static void parallax_finish_pass_f32(const parallax_trace32_ctx *c, const void *map, int u8,
                                                       int trilinear, int n, PARALLAX_STATE_ARGS,
                                                       float *PARALLAX_RESTRICT done) {
    const float *texels = c->texels;
    const int tw = c->tw, th = c->th, mw = c->mw, mh = c->mh, md = c->md;
    const float e_scale = c->e_scale, tol_w = c->tol_w, min_advance = c->min_advance;
    const float *block_max = c->block_max;
    const int bw = c->bw;
    const float side = (float)(1 << c->block_shift), inv_side = 1.0f / side;
    const float cells_x = c->cells_x, cells_y = c->cells_y;
    /* a ray's reciprocal speed across height cells from its speed across voxels (ru = 1 / |du mw|) */
    const float cell_u = (float)mw / (float)tw, cell_v = (float)mh / (float)th, cell_w = (float)md;
#define PARALLAX_FINISH_LOOP(U8, REPEAT, TRI)                                                                     \
    {                                                                                                             \
        for (int k = 0; k < n; ++k) {                                                                             \
            float d = PARALLAX_MAP_STEP(U8, REPEAT, TRI);                                                         \
            float gx, gy;                                                                                         \
            parallax_cell_f32 cell = parallax_cell_fetch_f32(texels, tw, th, REPEAT, xi[k], yi[k], xf[k], yf[k], \
                                                             a[k], b[k], t[k], &gx, &gy);                         \
            float rcu = ru[k] * cell_u, rcv = rv[k] * cell_v, rcw = rw[k] * cell_w;                               \
            float db = parallax_block_step_f32(block_max, bw, side, inv_side, cells_x, cells_y, gx, gy,           \
                                               cell.fx, cell.fy, 1.0f + t[k] * dw[k], a[k], b[k], rcu, rcv, rcw); \
            d = d > db ? d : db;                                                                                  \
            t[k] = parallax_cell_solve_f32(cell.h00, cell.h10, cell.h01, cell.h11, cell.fx, cell.fy, tol_w,       \
                                           min_advance, 1.0f, a[k], b[k], dw[k], rcu, rcv, rcw, t[k], d,          \
                                           &done[k]);                                                             \
        }                                                                                                         \
    }
    PARALLAX_EIGHT_WAYS(PARALLAX_FINISH_LOOP)
#undef PARALLAX_FINISH_LOOP
}

/* A tile's rays into the pool, all of them descending (the caller checks): the state above from
 * each ray's entry point (u0, v0; wrapped into the first tile with repeat), unit direction (dx, dy,
 * dz) and the map's scale, in one loop that vectorises (as scalar code, one ray at a time, it cost
 * more than a third of the map steps it set up). */
PARALLAX_NOINLINE static void parallax_tile_load_f32(
    const parallax_trace32_ctx *c, int n, double depth, float scale0, const double *PARALLAX_RESTRICT u0,
    const double *PARALLAX_RESTRICT v0, const double *PARALLAX_RESTRICT dx, const double *PARALLAX_RESTRICT dy,
    const double *PARALLAX_RESTRICT dz, float *PARALLAX_RESTRICT xi, float *PARALLAX_RESTRICT yi,
    float *PARALLAX_RESTRICT xf, float *PARALLAX_RESTRICT yf, float *PARALLAX_RESTRICT a,
    float *PARALLAX_RESTRICT b, float *PARALLAX_RESTRICT dw, float *PARALLAX_RESTRICT ru,
    float *PARALLAX_RESTRICT rv, float *PARALLAX_RESTRICT rw, float *PARALLAX_RESTRICT t,
    float *PARALLAX_RESTRICT scale, long long *PARALLAX_RESTRICT off) {
    const double W = c->tw, H = c->th;
    const float su = (float)c->mw / (float)c->tw, sv = (float)c->mh / (float)c->th, sw = (float)c->md;
    const int repeat = c->repeat;
    for (int k = 0; k < n; ++k) {
        double u = repeat ? u0[k] - floor(u0[k]) : u0[k];
        double v = repeat ? v0[k] - floor(v0[k]) : v0[k];
        double x = u * W - 0.5, y = v * H - 0.5;
        double fx = floor(x), fy = floor(y);
        float ak = (float)(dx[k] * W), bk = (float)(dy[k] * H), dwk = (float)(dz[k] / depth);
        xi[k] = (float)fx;
        yi[k] = (float)fy;
        xf[k] = (float)(x - fx);
        yf[k] = (float)(y - fy);
        a[k] = ak;
        b[k] = bk;
        dw[k] = dwk;
        float r = fabsf(ak * su);
        ru[k] = r > 1e-30f ? 1.0f / r : 1e30f;
        r = fabsf(bk * sv);
        rv[k] = r > 1e-30f ? 1.0f / r : 1e30f;
        r = fabsf(dwk * sw);
        rw[k] = r > 1e-30f ? 1.0f / r : 1e30f;
        t[k] = 0.0f;
        scale[k] = scale0;
        off[k] = 0;
    }
}

/* Each of a tile's n rays its map (the refined maps, count > 1): among the maps 1 .. count - 1 whose
 * cone (axes[m], cos_half[m]) holds the ray's unit direction (dx, dy, dz), the one with the nearest
 * axis, else map 0 (the Euclidean map); as off (the map's offset, volume voxels each) and scale.
 * Maps outer, rays inner, so that the loop over the rays vectorises (one ray at a time, thirteen
 * bins cost more than the ray's map steps). */
PARALLAX_NOINLINE static void parallax_choose_maps(int n, int count, const double *PARALLAX_RESTRICT axes,
                                                   const double *PARALLAX_RESTRICT cos_half,
                                                   const double *PARALLAX_RESTRICT scales, long long volume,
                                                   const double *PARALLAX_RESTRICT dx,
                                                   const double *PARALLAX_RESTRICT dy,
                                                   const double *PARALLAX_RESTRICT dz,
                                                   double *PARALLAX_RESTRICT best_c, int *PARALLAX_RESTRICT best,
                                                   long long *PARALLAX_RESTRICT off, float *PARALLAX_RESTRICT scale) {
    for (int k = 0; k < n; ++k) {
        best_c[k] = -2.0;
        best[k] = 0;
    }
    for (int m = 1; m < count; ++m) {
        const double ax = axes[3 * m], ay = axes[3 * m + 1], az = axes[3 * m + 2], ch = cos_half[m];
        for (int k = 0; k < n; ++k) {
            double c = dx[k] * ax + dy[k] * ay + dz[k] * az;
            int take = (c >= ch) & (c > best_c[k]);
            best[k] = take ? m : best[k];
            best_c[k] = take ? c : best_c[k];
        }
    }
    for (int k = 0; k < n; ++k) {
        off[k] = best[k] * volume;
        scale[k] = (float)scales[best[k]];
    }
}

#undef PARALLAX_STATE_ARGS
#undef PARALLAX_EIGHT_WAYS
#undef PARALLAX_MAP_STEP

#endif
