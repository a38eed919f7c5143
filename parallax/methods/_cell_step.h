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
 * loop over restrict-qualified arrays it vectorises with gathers.
 */
#ifndef PARALLAX_CELL_STEP_H
#define PARALLAX_CELL_STEP_H

#include <math.h>

#if defined(__GNUC__) || defined(__clang__)
#define PARALLAX_CELL_INLINE inline __attribute__((always_inline))
#else
#define PARALLAX_CELL_INLINE inline
#endif

/* 1 / |rate| for the cell step's rcu, rcv, rcw (1e300 for a rate of 0: that exit is never the nearest). */
static PARALLAX_CELL_INLINE double parallax_reciprocal_speed(double rate) {
    double a = fabs(rate);
    return a > 1e-300 ? 1.0 / a : 1e300;
}

/* One in-cell step of one ray: returns the new t and sets *done (0 go on, 1 within the tolerance,
 * 2 on the crossing; a double: with an int here gcc 12 reports "no vectype" and gives up).  dist:
 * the method's safe step at the ray's point; rcu, rcv: 1 / |du Wt|, 1 / |dv Ht| (cells per unit t),
 * rcw: 1 / |dw| (parallax_reciprocal_speed, or kept per ray by the caller). */
static PARALLAX_CELL_INLINE double parallax_cell_step(const float *texels, int Wt, int Ht, const int repeat,
                                                      double tol_w, double min_advance, double ou, double ov,
                                                      double du, double dv, double dw, double rcu, double rcv,
                                                      double rcw, double t, double dist, double *done) {
    const double Wd = Wt, Hd = Ht;
    double u = ou + t * du, v = ov + t * dv, w = 1.0 + t * dw;
    double uu = repeat ? u - floor(u) : u, vv = repeat ? v - floor(v) : v;
    /* the cell under the point (repeat: uu, vv in [0, 1), so the left index is in [-1, W - 1] and
     * one compare wraps it; clamp: clamped indices) */
    double x = uu * Wd - 0.5, y = vv * Hd - 0.5;
    double a = du * Wd, b = dv * Hd;
    double x0 = a >= 0.0 ? floor(x) : ceil(x) - 1.0;
    double y0 = b >= 0.0 ? floor(y) : ceil(y) - 1.0;
    double fx = x - x0, fy = y - y0;
    double x0c = x0 >= -1.0 ? x0 : -1.0; /* a finite value in range for the conversion */
    x0c = x0c <= Wd ? x0c : Wd;
    double y0c = y0 >= -1.0 ? y0 : -1.0;
    y0c = y0c <= Hd ? y0c : Hd;
    int i = (int)x0c, j = (int)y0c;
    int ia, ib, ja, jb;
    if (repeat) {
        ia = i < 0 ? i + Wt : i;
        ia = ia >= Wt ? ia - Wt : ia;
        ja = j < 0 ? j + Ht : j;
        ja = ja >= Ht ? ja - Ht : ja;
        ib = ia + 1 < Wt ? ia + 1 : 0;
        jb = ja + 1 < Ht ? ja + 1 : 0;
    } else {
        ia = i < 0 ? 0 : (i >= Wt ? Wt - 1 : i);
        ib = i + 1 < 0 ? 0 : (i + 1 >= Wt ? Wt - 1 : i + 1);
        ja = j < 0 ? 0 : (j >= Ht ? Ht - 1 : j);
        jb = j + 1 < 0 ? 0 : (j + 1 >= Ht ? Ht - 1 : j + 1);
    }
    double h00 = texels[ja * Wt + ia], h10 = texels[ja * Wt + ib];
    double h01 = texels[jb * Wt + ia], h11 = texels[jb * Wt + ib];
    double hx = h10 - h00, hy = h01 - h00, hxy = h00 - h10 - h01 + h11;
    double above = w - (h00 + hx * fx + hy * fy + hxy * fx * fy);
    /* where the ray leaves the cell (or, far below the floor, has surely hit) */
    /* rcu, rcv: 1 / |a|, 1 / |b| (cells per unit t), rcw: 1 / |dw|, from the rays' reciprocal
     * speeds (parallax_finish_pass): no division here */
    double tx = (a > 0.0 ? 1.0 - fx : (a < 0.0 ? fx : INFINITY)) * rcu;
    double ty = (b > 0.0 ? 1.0 - fy : (b < 0.0 ? fy : INFINITY)) * rcv;
    double tf = (w + 1.0) * rcw;
    double tau = tx < ty ? tx : ty;
    tau = tau < tf ? tau : tf;
    /* the first crossing of the patch: f(s) = qc + qb s + qa s^2, f(0) = above */
    double qc = above;
    double qb = dw - (hx * a + hy * b + hxy * (fx * b + fy * a));
    double qa = -hxy * a * b;
    int small = (fabs(qa) < 1e-300) | (fabs(qa) * tau < 1e-12 * fabs(qb));
    double lin = qb < 0.0 ? -qc / qb : INFINITY;
    double disc = qb * qb - 4.0 * qa * qc;
    double sq = sqrt(disc > 0.0 ? disc : 0.0);
    double qq = qb >= 0.0 ? -0.5 * (qb + sq) : -0.5 * (qb - sq);
    double r1 = qq / qa, r2 = qc / qq;
    r1 = r1 > 0.0 ? r1 : INFINITY;
    r2 = (r2 > 0.0) & (qq != 0.0) ? r2 : INFINITY;
    double best = r1 < r2 ? r1 : r2;
    best = disc >= 0.0 ? best : INFINITY;
    best = small ? lin : best;
    best = qc <= 0.0 ? 0.0 : best;
    int crosses = best <= tau;
    double step = crosses ? best : tau;
    /* rounding: a crossing the roots missed still shows as a sign change at the cell's end */
    crosses = crosses | (qc + (qb + qa * tau) * tau <= 0.0);
    int within = above <= tol_w;
    /* Both steps are safe: take the longer.  A ray on a cell edge (to rounding) next to the surface
     * could get two steps below t's resolution and stall: advance at least min_advance. */
    double adv = dist > step ? dist : step;
    adv = adv > min_advance ? adv : min_advance;
    adv = crosses ? step : adv;
    *done = within ? 1 : (crosses ? 2 : 0);
    return within ? t : t + adv;
}

#endif
