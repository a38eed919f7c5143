/* The exact in-cell step both finishes take (the distance tracer's, parallax/methods/_distance_finish.h,
 * and cone's, _cone_finish.h): one implementation, so the two cannot drift.
 *
 * Per ray: read the four texels of the height-map cell under the point, then
 *   - stop when the ray is at most tol_w above the bilinear surface;
 *   - else, if the ray crosses the cell's bilinear patch before it leaves the cell, go exactly to
 *     the crossing and stop (the ray is free up to here, so that crossing is its first hit);
 *   - else advance by the larger of the method's safe step (dist: a distance map's box step, the
 *     textbook map's distance, a cone step) and the exact step to the cell's exit (both are safe),
 *     and at least min_advance.
 * The crossing: with the point at (fx, fy) in its texel-centre cell (the cell ahead on a boundary,
 * chosen by the direction's sign, so the step is never zero), the ray's height above the patch is
 * f(s) = qc + qb s + qa s^2 along the ray; its first positive root before the exit (tau) is the
 * crossing.
 *
 * Written in C, with every choice a select, for the reason _tile_sampling.h gives: inside a Cython
 * tile kernel gcc 12 reports "no vectype" and keeps such a loop scalar; as an inlined function in a
 * loop over restrict-qualified arrays it vectorises with gathers.  The cone tracer keeps its rays in
 * double and re-bases each one at its point before the step (_cone_finish.h).
 */
#ifndef PARALLAX_CELL_STEP_H
#define PARALLAX_CELL_STEP_H

#include <math.h>

#if defined(__GNUC__) || defined(__clang__)
#define PARALLAX_CELL_INLINE inline __attribute__((always_inline))
#else
#define PARALLAX_CELL_INLINE inline
#endif

/* The step is computed in single precision, sixteen rays to a 512-bit vector instead of eight
 * (measured in docs/performance.md, "Distance maps, fifth session").  Single precision holds
 * because the ray is kept in *local* coordinates: its point is (xi + lx, yi + ly, w0 + t dw) in texel-centre space, with xi, yi the integer cell of its entry point and
 * lx = xf + t a, ly = yf + t b the texels it has come since, so every float here is no larger than
 * the distance travelled, and rounding moves the point by a few float spacings of that (1e-6 texel
 * after 10 texels, 6e-5 after 1000), whatever the map's size (below 2^22 texels a side, which the
 * caller checks) and however far from the first tile the ray entered; absolute uv in float would
 * lose 1e-4 texel on a 1024^2 map, a quarter texel 3000 tiles out.  Two rules that double did not
 * need:
 *   - a point within SNAP of the cell's exit (rounding of the previous step's t can leave it just
 *     short) counts as in the next cell, so it does not take a near-zero step there (the next
 *     cell's patch is evaluated 1e-5 texel outside itself: the surface is continuous across the
 *     edge, and that sliver of the ray was already checked by the step that led here);
 *   - the least advance grows with t (2 ulp of t), so that t + adv > t in float.
 * The step is written in two halves, parallax_cell_fetch_f32 (where the point is, and the four
 * texels of its cell) and parallax_cell_solve_f32 (the arithmetic); a caller runs them back to back
 * (running a whole pass's fetches first, to have their cache misses in flight together, gained
 * nothing measurable).  a, b: the ray's speed in texels per unit t along x, y (du W, dv H); rcu =
 * 1 / |a|, rcv = 1 / |b|, rcw = 1 / |dw| (1e30 for a zero rate); solve returns the new t and sets
 * *done (0 go on; 1 within the tolerance where it stands; 2 on the crossing; 3 advanced to a point
 * of this cell within the tolerance, where the next step would stop without moving; a float, not an
 * int: with an int gcc 12 reports "no vectype" and gives up).  dist: the method's safe step at the
 * ray's point. */
#define PARALLAX_CELL_SNAP 1.52587890625e-05f /* 2^-16 of a cell */

/* What parallax_cell_solve_f32 needs from memory: the cell's four texels and the point in it. */
typedef struct {
    float h00, h10, h01, h11; /* the cell's corner heights */
    float fx, fy;             /* the point in the cell (texel-centre space, [0, 1] up to SNAP) */
} parallax_cell_f32;

/* Locate the ray's cell and read its four texels; *gx_out, *gy_out: the cell's left column and top row
 * (repeat: wrapped into the tile; clamp: as they are, -1 .. W and -1 .. H, before the clamp).  (Out
 * through pointers: as two more fields of the struct returned, gcc 12 vectorised no uint8 map's
 * loop, "no vectype".) */
static PARALLAX_CELL_INLINE parallax_cell_f32 parallax_cell_fetch_f32(const float *texels, int Wt, int Ht,
                                                                      const int repeat, float xi, float yi,
                                                                      float xf, float yf, float a, float b,
                                                                      float t, float *gx_out, float *gy_out) {
    const float Wd = (float)Wt, Hd = (float)Ht;
    parallax_cell_f32 c;
    float lx = xf + t * a, ly = yf + t * b;
    /* the cell under the point (the one ahead on a boundary), as an offset from (xi, yi) */
    float cx = a >= 0.0f ? floorf(lx) : ceilf(lx) - 1.0f;
    float cy = b >= 0.0f ? floorf(ly) : ceilf(ly) - 1.0f;
    float fx = lx - cx, fy = ly - cy;
    float snap_x = (a > 0.0f) & (fx > 1.0f - PARALLAX_CELL_SNAP) ? 1.0f
                   : ((a < 0.0f) & (fx < PARALLAX_CELL_SNAP) ? -1.0f : 0.0f);
    float snap_y = (b > 0.0f) & (fy > 1.0f - PARALLAX_CELL_SNAP) ? 1.0f
                   : ((b < 0.0f) & (fy < PARALLAX_CELL_SNAP) ? -1.0f : 0.0f);
    cx += snap_x;
    cy += snap_y;
    c.fx = fx - snap_x;
    c.fy = fy - snap_y;
    /* the cell's left column and top row: integers, exact in float below 2^24 */
    float gx = xi + cx, gy = yi + cy;
    int ia, ib, ja, jb;
    if (repeat) {
        /* wrap into [0, W): one multiply by 1 / W, then one correction each way for its rounding */
        gx = gx - Wd * floorf(gx * (1.0f / Wd));
        gx = gx < 0.0f ? gx + Wd : (gx >= Wd ? gx - Wd : gx);
        gy = gy - Hd * floorf(gy * (1.0f / Hd));
        gy = gy < 0.0f ? gy + Hd : (gy >= Hd ? gy - Hd : gy);
        /* and a clamp: past 2^24 (a ray that has run far, t huge) the wrap itself rounds away, and
         * NaN (a non-finite ray) lands on 0 */
        gx = gx >= 0.0f ? (gx <= Wd - 1.0f ? gx : Wd - 1.0f) : 0.0f;
        gy = gy >= 0.0f ? (gy <= Hd - 1.0f ? gy : Hd - 1.0f) : 0.0f;
        ia = (int)gx;
        ja = (int)gy;
        *gx_out = gx;
        *gy_out = gy;
        ib = ia + 1 < Wt ? ia + 1 : 0;
        jb = ja + 1 < Ht ? ja + 1 : 0;
    } else {
        gx = gx >= -1.0f ? gx : -1.0f; /* a finite value in range for the conversion (NaN: -1) */
        gx = gx <= Wd ? gx : Wd;
        gy = gy >= -1.0f ? gy : -1.0f;
        gy = gy <= Hd ? gy : Hd;
        int i = (int)gx, j = (int)gy;
        *gx_out = gx;
        *gy_out = gy;
        ia = i < 0 ? 0 : (i >= Wt ? Wt - 1 : i);
        ib = i + 1 < 0 ? 0 : (i + 1 >= Wt ? Wt - 1 : i + 1);
        ja = j < 0 ? 0 : (j >= Ht ? Ht - 1 : j);
        jb = j + 1 < 0 ? 0 : (j + 1 >= Ht ? Ht - 1 : j + 1);
    }
    c.h00 = texels[ja * Wt + ia];
    c.h10 = texels[ja * Wt + ib];
    c.h01 = texels[jb * Wt + ia];
    c.h11 = texels[jb * Wt + ib];
    return c;
}

/* The arithmetic half: from the fetched cell (parallax_cell_f32's fields, passed one by one: a struct
 * argument here keeps gcc 12 from vectorising the caller's loop, "no vectype"), the new t (and
 * *done). */
static PARALLAX_CELL_INLINE float parallax_cell_solve_f32(float h00, float h10, float h01, float h11, float fx,
                                                          float fy, float tol_w, float min_advance, float w0, float a,
                                                          float b, float dw, float rcu, float rcv, float rcw, float t,
                                                          float dist, float *done) {
    float w = w0 + t * dw;
    float hx = h10 - h00, hy = h01 - h00, hxy = h00 - h10 - h01 + h11;
    float above = w - (h00 + hx * fx + hy * fy + hxy * fx * fy);
    float tx = (a > 0.0f ? 1.0f - fx : (a < 0.0f ? fx : INFINITY)) * rcu;
    float ty = (b > 0.0f ? 1.0f - fy : (b < 0.0f ? fy : INFINITY)) * rcv;
    float tf = (w + 1.0f) * rcw;
    float tau = tx < ty ? tx : ty;
    tau = tau < tf ? tau : tf;
    /* the first crossing of the patch: f(s) = qc + qb s + qa s^2, f(0) = above ("small": the
     * quadratic term is below float's resolution of the linear one over the cell) */
    float qc = above;
    float qb = dw - (hx * a + hy * b + hxy * (fx * b + fy * a));
    float qa = -hxy * a * b;
    int small = (fabsf(qa) < 1e-30f) | (fabsf(qa) * tau < 1e-6f * fabsf(qb));
    float lin = qb < 0.0f ? -qc / qb : INFINITY;
    float disc = qb * qb - 4.0f * qa * qc;
    float sq = sqrtf(disc > 0.0f ? disc : 0.0f);
    float qq = qb >= 0.0f ? -0.5f * (qb + sq) : -0.5f * (qb - sq);
    float r1 = qq / qa, r2 = qc / qq;
    r1 = r1 > 0.0f ? r1 : INFINITY;
    r2 = (r2 > 0.0f) & (qq != 0.0f) ? r2 : INFINITY;
    float best = r1 < r2 ? r1 : r2;
    best = disc >= 0.0f ? best : INFINITY;
    best = small ? lin : best;
    best = qc <= 0.0f ? 0.0f : best;
    int crosses = best <= tau;
    float step = crosses ? best : tau;
    /* rounding: a crossing the roots missed still shows as a sign change at the cell's end */
    crosses = crosses | (qc + (qb + qa * tau) * tau <= 0.0f);
    int within = above <= tol_w;
    /* Both steps are safe: take the longer.  A ray on a cell edge (to rounding) next to the surface
     * could get two steps below t's resolution and stall: advance at least min_advance. */
    float least = min_advance + t * 2.384185791015625e-07f; /* + 2 ulp of t (2^-22 t) */
    float adv = dist > step ? dist : step;
    adv = adv > least ? adv : least;
    adv = crosses ? step : adv;
    /* An advance that ends inside this cell ends where the ray's height above its patch is f(adv):
     * within the tolerance, the ray stops there now, not after the next step's fetch finds it. */
    int lands = (adv <= tau) & (qc + (qb + qa * adv) * adv <= tol_w);
    *done = within ? 1.0f : (crosses ? 2.0f : (lands ? 3.0f : 0.0f));
    return within ? t : t + adv;
}

#endif
