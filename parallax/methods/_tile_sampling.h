/* Heights of a tile of sample points, for the tiled ray marches (parallax/methods/_layered.pyx).
 *
 * The same surface as bilinear_height in parallax/_sampling.pxd, operation for operation (so the
 * results are bit-identical): bilinear between texel centres, repeat (wrap) or clamp addressing.
 * It is written here, in C, for one reason: the loop over the tile must stay a function of its
 * own.  Inlined into the tile kernel, gcc 12 no longer vectorises it ("no vectype" on the texel
 * reads); as a separate function with restrict-qualified arrays it runs with vector gathers.
 * Cython has no way to mark a function noinline, hence this header.
 */
#ifndef PARALLAX_TILE_SAMPLING_H
#define PARALLAX_TILE_SAMPLING_H

#include <math.h>
#include <stddef.h>

#if defined(__GNUC__) || defined(__clang__)
#define PARALLAX_NOINLINE __attribute__((noinline))
#define PARALLAX_RESTRICT __restrict__
#else
#define PARALLAX_NOINLINE
#define PARALLAX_RESTRICT
#endif

/* Texel indices are 32-bit (HeightField accepts at most 2^31 - 1 texels): on AMD Zen 4 the gathers
 * with 32-bit indices made the layered march 9 % faster than with 64-bit ones. */
static inline double parallax_corners(const float *texels, int W, double x, double y, int i0, int i1, int j0,
                                      int j1) {
    double fx = x - floor(x), fy = y - floor(y);
    double h00 = texels[j0 * W + i0];
    double h10 = texels[j0 * W + i1];
    double h01 = texels[j1 * W + i0];
    double h11 = texels[j1 * W + i1];
    return (h00 * (1.0 - fx) + h10 * fx) * (1.0 - fy) + (h01 * (1.0 - fx) + h11 * fx) * fy;
}

static inline double parallax_height_repeat(const float *texels, int W, int H, double u, double v) {
    u = u - floor(u); /* wrap first: uv far outside [0, 1] never overflows the conversion */
    v = v - floor(v);
    double x = u * W - 0.5, y = v * H - 0.5;
    int i0 = (int)floor(x), j0 = (int)floor(y);
    /* After the wrap the left / top index is -1 .. W - 1, and -1 wraps to W - 1.  Only a
     * non-finite uv (inf - floor(inf) is NaN) gives anything else, and the conversion of NaN
     * gives INT_MIN (x86) or 0 (ARM): the same select sends every negative index to W - 1, so no
     * input indexes outside the texels, at no cost over the plain wrap (a clamp of u, v before it
     * cost the layered march 4 %). */
    i0 = i0 < 0 ? W - 1 : i0;
    j0 = j0 < 0 ? H - 1 : j0;
    int i1 = i0 + 1, j1 = j0 + 1;
    i1 = i1 >= W ? i1 - W : i1;
    j1 = j1 >= H ? j1 - H : j1;
    return parallax_corners(texels, W, x, y, i0, i1, j0, j1);
}

static inline double parallax_height_clamp(const float *texels, int W, int H, double u, double v) {
    u = u >= -1.0 ? u : -1.0; /* NaN fails the compare: -1 */
    u = u <= 2.0 ? u : 2.0;
    v = v >= -1.0 ? v : -1.0;
    v = v <= 2.0 ? v : 2.0;
    double x = u * W - 0.5, y = v * H - 0.5;
    int i0 = (int)floor(x), j0 = (int)floor(y);
    int i1 = i0 + 1, j1 = j0 + 1;
    i0 = i0 < 0 ? 0 : (i0 >= W ? W - 1 : i0);
    i1 = i1 < 0 ? 0 : (i1 >= W ? W - 1 : i1);
    j0 = j0 < 0 ? 0 : (j0 >= H ? H - 1 : j0);
    j1 = j1 < 0 ? 0 : (j1 >= H ? H - 1 : j1);
    return parallax_corners(texels, W, x, y, i0, i1, j0, j1);
}

/* height[r] = h(u[r], v[r]) for r < count. */
PARALLAX_NOINLINE static void parallax_sample_tile(int count, const double *PARALLAX_RESTRICT u,
                                                   const double *PARALLAX_RESTRICT v, double *PARALLAX_RESTRICT height,
                                                   const float *texels, int W, int H, int repeat) {
    if (repeat) {
        for (int r = 0; r < count; ++r)
            height[r] = parallax_height_repeat(texels, W, H, u[r], v[r]);
    } else {
        for (int r = 0; r < count; ++r)
            height[r] = parallax_height_clamp(texels, W, H, u[r], v[r]);
    }
}

#endif
