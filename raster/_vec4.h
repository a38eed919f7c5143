/* Four-float (RGBA) blends for the texture kernels.
 *
 * gcc does not vectorise the per-channel loop of a bilinear blend on its own (it emits sixteen
 * scalar loads and FMAs a sample), so the blend is written once here with GCC/Clang vector
 * extensions: four 16-byte loads and four multiply-adds on one register, on any architecture the
 * compiler targets (SSE, AVX, NEON).  Other compilers get the same arithmetic as a scalar loop.
 * The operation order is identical in both versions: ((t00 w00 + t10 w10) + t01 w01) + t11 w11.
 */
#ifndef RASTER_VEC4_H
#define RASTER_VEC4_H

#include <string.h>

/* A read prefetch of the cache line at p, kept in every cache level (a no-op where the compiler has
 * no builtin). */
#if defined(__GNUC__) || defined(__clang__)
#define raster_prefetch(p) __builtin_prefetch((p), 0, 3)
#else
#define raster_prefetch(p) ((void)(p))
#endif

#if defined(__GNUC__) || defined(__clang__)

typedef float raster_vec4 __attribute__((vector_size(16)));

static inline raster_vec4 raster_load4(const float *p) {
    raster_vec4 v;
    memcpy(&v, p, sizeof v); /* an unaligned load; compiles to one vector move */
    return v;
}

/* out[0:4] = w00 t00 + w10 t10 + w01 t01 + w11 t11 (texels of 4 floats each). */
static inline void raster_blend4(const float *t00, const float *t10, const float *t01, const float *t11,
                                 float w00, float w10, float w01, float w11, float *out) {
    raster_vec4 r = raster_load4(t00) * w00 + raster_load4(t10) * w10 + raster_load4(t01) * w01
                    + raster_load4(t11) * w11;
    memcpy(out, &r, sizeof r);
}

/* acc[0:4] += the same blend. */
static inline void raster_blend4_add(const float *t00, const float *t10, const float *t01, const float *t11,
                                     float w00, float w10, float w01, float w11, float *acc) {
    raster_vec4 r = raster_load4(t00) * w00 + raster_load4(t10) * w10 + raster_load4(t01) * w01
                    + raster_load4(t11) * w11;
    r += raster_load4(acc);
    memcpy(acc, &r, sizeof r);
}

#else

static inline void raster_blend4(const float *t00, const float *t10, const float *t01, const float *t11,
                                 float w00, float w10, float w01, float w11, float *out) {
    for (int c = 0; c < 4; ++c)
        out[c] = t00[c] * w00 + t10[c] * w10 + t01[c] * w01 + t11[c] * w11;
}

static inline void raster_blend4_add(const float *t00, const float *t10, const float *t01, const float *t11,
                                     float w00, float w10, float w01, float w11, float *acc) {
    for (int c = 0; c < 4; ++c)
        acc[c] += t00[c] * w00 + t10[c] * w10 + t01[c] * w01 + t11[c] * w11;
}

#endif
#endif
