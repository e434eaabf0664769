/* Rasterisation of the 11 projected cones and the per-(pose, view) reductions.
 *
 * One work-item per (pose, view), work-group size 1.  A projected cone is the
 * convex hull of its two end discs: disc 1, disc 2 and the tangent quadrilateral
 * between them (four half-planes, turned once per cone into up to four upper
 * and four lower x-bounds x = i + s y, plus row limits for horizontal edges).  The hull is
 * convex, so every row holds one span [lo, hi]; pixel (x, y) is covered when its
 * centre lies inside, i.e. ceil(lo) <= x <= floor(hi).  Rows are done 16 at a
 * time as float16; spans become 32-bit masks (for the words the 16 rows touch)
 * OR-ed into a band of SC_BAND rows
 * laid out [word][row] in local memory, then popcount(model & silhouette) and
 * popcount(model) are taken over the band, so overlaps of parts count once.
 *
 * points: (N, 22, 4) float  sphere centres and radii, world mm (kinematics.cl); each
 *        work-item projects its pose's spheres into its view itself (project.h).
 * cams:  (V, SC_CAM_STRIDE) float camera records (common.h).
 * sil:   (V, words, rows16) uint  silhouette bits, transposed, rows padded to 16.
 * edt:   (V, H, W) float  distance to the nearest image edge (px).
 * ring:  (2 * SC_SAMPLES, 2) float  unit vectors, for cones seen end-on.
 * terms: (N, V, SC_TERMS) float  model area (px), intersection (px), edge term in
 *        [0, 1] (mean of max(0, 1 - d / d_max) over 22 * SC_SAMPLES points), valid;
 *        with SC_KEYPOINTS, fifth: sum_j w_j / (1 + d_j^2 / sigma_j^2) (keypoints).
 * band:  local, words * SC_BAND uint.
 * With SC_KEYPOINTS = J (1..16; the host defines it only when w3 > 0, so that the
 * fitness without keypoints compiles to the same code as before) two more arguments:
 * kmap:  (16, 4) float  per keypoint: sphere a, sphere b, offset t, tol (mm); the
 *        keypoint is the point a + t (b - a) of the sphere centres.
 * kp:    (V, 16, 4) float  per view and keypoint: target u, v (px), weight w >= 0, 0.
 *        The point is projected like the spheres (project.h) with radius tol, so
 *        sigma_j = f_mean * tol / z_cam; a point with z_cam - tol < near counts 0.
 * With SC_OCCLUSION (defined by the host only for a fitness built with occlusion on,
 * so that the fitness without it compiles to the same code as before) one more:
 * care:  (V, words, rows16) uint  care bits, laid out like sil: 1 = the pixel counts,
 *        0 = hidden by someone in front.  Then the model area is popcount(model & care)
 *        and the edge term the mean over the visible samples only (a sample is hidden
 *        when the pixel nearest to it, round(x), round(y), is; samples off the image
 *        stay visible and count 0), 0 when no sample is visible.
 * With SC_GROUPS (defined by the host only for a fitness that scores several people's
 * poses in one launch, each against their own observation) two more arguments:
 * group: (N,) int  the group (person) of each pose;
 * slots: (G, 4) int  per group the offsets of its images in the buffers: sil and care
 *        (uints), edt (floats), kp (floats), 0; the buffers hold the groups' images one
 *        after another (groups that share an image may share its offset).
 */
#include "common.h"
#include "project.h"

#ifndef SC_BAND
#define SC_BAND 64
#endif
#ifndef SC_SAMPLES
#define SC_SAMPLES 8      /* edge samples per tangent segment */
#endif
#ifdef SC_KEYPOINTS
#define SC_TERMS 5
#define SC_KP_PARAMS , __constant float *kmap, __global const float *kp
#define SC_KP_ARGS , kmap, kp
#else
#define SC_TERMS 4
#define SC_KP_PARAMS
#define SC_KP_ARGS
#endif
#ifdef SC_OCCLUSION
#define SC_OCC_PARAMS , __global const uint *care
#define SC_OCC_ARGS , care
#else
#define SC_OCC_PARAMS
#define SC_OCC_ARGS
#endif

#ifdef SC_GROUPS
#define SC_GRP_PARAMS , __global const int *group, __constant int *slots
#else
#define SC_GRP_PARAMS
#endif

#if defined(__clang__) && !defined(SC_PORTABLE)
#define SC_FLOORF(x) __builtin_floorf(x)
#define SC_TO_INT16(x) __builtin_convertvector((x), int16)
#define SC_TO_FLOAT16(x) __builtin_convertvector((x), float16)
#else
/* 16-wide conversions as two 8-wide ones: PoCL 3.0 on a CPU whose builtin library
 * is the AVX-512 one but whose code is generated for an LLVM CPU without it aborts
 * on convert_int16 / convert_float16 ("Cannot select ... CVTTP2SI / FILD"). */
#define SC_FLOORF(x) floor(x)
#define SC_TO_INT16(x) ((int16)(convert_int8((x).lo), convert_int8((x).hi)))
#define SC_TO_FLOAT16(x) ((float16)(convert_float8((x).lo), convert_float8((x).hi)))
#endif

/* Square root of a float16 (PoCL cannot select fsqrt for 16 lanes on AVX2:
 * there it is done as two float8 halves).  Arguments must be >= 0. */
#if defined(SC_HAVE_AVX512)
#define SC_SQRT16_NATIVE(x) __builtin_ia32_sqrtps512((x), 4)
#elif defined(__clang__) && !defined(SC_PORTABLE) && defined(__AVX__) && defined(__x86_64__)
#define SC_SQRT8(x) __builtin_ia32_sqrtps256(x)
#else
#define SC_SQRT8(x) sqrt(x)
#endif
SC_INLINE SC_TARGET float16 sc_sqrt16(float16 x) {
#if defined(SC_SQRT16_NATIVE)
    return SC_SQRT16_NATIVE(x);
#else
    float16 r;
    r.lo = SC_SQRT8(x.lo);
    r.hi = SC_SQRT8(x.hi);
    return r;
#endif
}

/* Lane-wise popcount of a uint16 (VPOPCNTD where the CPU has it, else the
 * branch-free bit-count, which vectorises everywhere). */
SC_INLINE SC_TARGET uint16 sc_popcount16(uint16 x) {
#if defined(SC_HAVE_VPOPCNT)
    return as_uint16(__builtin_ia32_vpopcntd_512(as_int16(x)));
#else
    x = x - ((x >> (uint16)1u) & (uint16)0x55555555u);
    x = (x & (uint16)0x33333333u) + ((x >> (uint16)2u) & (uint16)0x33333333u);
    x = (x + (x >> (uint16)4u)) & (uint16)0x0f0f0f0fu;
    return (x * (uint16)0x01010101u) >> (uint16)24u;
#endif
}

SC_INLINE SC_TARGET uint sc_hsum16u(uint16 v) {
    uint8 a = v.lo + v.hi; uint4 b = a.lo + a.hi; uint2 c = b.lo + b.hi;
    return c.x + c.y;
}
SC_INLINE SC_TARGET float sc_hsum16f(float16 v) {
    float8 a = v.lo + v.hi; float4 b = a.lo + a.hi; float2 c = b.lo + b.hi;
    return c.x + c.y;
}
SC_INLINE SC_TARGET int sc_hmin16(int16 v) {
    int8 a = v.lo < v.hi ? v.lo : v.hi; int4 b = a.lo < a.hi ? a.lo : a.hi;
    int2 c = b.lo < b.hi ? b.lo : b.hi;
    return c.x < c.y ? c.x : c.y;
}
SC_INLINE SC_TARGET int sc_hmax16(int16 v) {
    int8 a = v.lo > v.hi ? v.lo : v.hi; int4 b = a.lo > a.hi ? a.lo : a.hi;
    int2 c = b.lo > b.hi ? b.lo : b.hi;
    return c.x > c.y ? c.x : c.y;
}

/* The edge distances d00 d01 (row y0) and d10 d11 (row y1) of 16 lanes from the 64-bit
 * pairs (D[i], D[i + 1]) gathered for row y0 (a0: lanes 0-7, a1: 8-15) and row y1 (b0, b1):
 * low halves hold column x0, high halves x0 + 1; split in registers, not through memory
 * (no store-forwarding stalls). */
#define SC_SPLIT_PAIRS(a0, a1, b0, b1) \
    const uint16 u00 = (uint16)(__builtin_convertvector(a0, uint8), __builtin_convertvector(a1, uint8)); \
    const uint16 u01 = (uint16)(__builtin_convertvector(a0 >> (ulong8)32, uint8), \
                                __builtin_convertvector(a1 >> (ulong8)32, uint8)); \
    const uint16 u10 = (uint16)(__builtin_convertvector(b0, uint8), __builtin_convertvector(b1, uint8)); \
    const uint16 u11 = (uint16)(__builtin_convertvector(b0 >> (ulong8)32, uint8), \
                                __builtin_convertvector(b1 >> (ulong8)32, uint8)); \
    const float16 d00 = as_float16(u00), d01 = as_float16(u01), d10 = as_float16(u10), d11 = as_float16(u11)

/* Edge-term contributions max(0, 1 - d / d_max) of 16 samples at (x, y), the
 * distance bilinearly interpolated; a sample off the image, or in a lane that
 * is not live, contributes 0.  Vector arithmetic, scalar lookups. */
SC_INLINE SC_TARGET float16 sc_edge16(__global const float *D, int W, int H, float16 x, float16 y,
                                      float inv_dmax, int16 live) {
    const float16 Wm = (float16)((float)(W - 1)), Hm = (float16)((float)(H - 1)), z = (float16)0.0f;
    const int16 on = live & (x >= z) & (y >= z) & (x <= Wm) & (y <= Hm);
    const float16 xc = x > z ? (x < Wm ? x : Wm) : z, yc = y > z ? (y < Hm ? y : Hm) : z;
    const int16 x0 = SC_TO_INT16(xc), y0 = SC_TO_INT16(yc);
    const int16 x1 = x0 + (int16)1 < (int16)W ? x0 + (int16)1 : (int16)(W - 1);
    const int16 y1 = y0 + (int16)1 < (int16)H ? y0 + (int16)1 : (int16)(H - 1);
    const float16 fx = xc - SC_TO_FLOAT16(x0), fy = yc - SC_TO_FLOAT16(y0);
    const int16 r0 = y0 * (int16)W, r1 = y1 * (int16)W;
#if defined(SC_HAVE_AVX512)
    /* D[i], D[i + 1] as one (unaligned) 64-bit load, 8 lanes per VPGATHERDQ, straight
     * into registers (the padding at the buffer's end covers the last pixel; where
     * x1 = x0, the last column, the second value has weight 0).  PoCL's CPU device has
     * one flat address space, so the global pointer is passed on as an address. */
    const __private void *base = (const __private void *)(size_t)D;
    const int16 i0 = r0 + x0, i1 = r1 + x0;
    const ulong8 a0 = as_ulong8(__builtin_ia32_gathersiv8di((long8)0, base, i0.lo, (uchar)0xff, 4));
    const ulong8 a1 = as_ulong8(__builtin_ia32_gathersiv8di((long8)0, base, i0.hi, (uchar)0xff, 4));
    const ulong8 b0 = as_ulong8(__builtin_ia32_gathersiv8di((long8)0, base, i1.lo, (uchar)0xff, 4));
    const ulong8 b1 = as_ulong8(__builtin_ia32_gathersiv8di((long8)0, base, i1.hi, (uchar)0xff, 4));
    SC_SPLIT_PAIRS(a0, a1, b0, b1);
#elif defined(__clang__) && !defined(SC_PORTABLE) && defined(__x86_64__)
    /* x86: D[i], D[i + 1] as one (unaligned) 64-bit load; the buffer has padding
     * at its end, and where x1 = x0 (last column) the second value has weight 0 */
    __attribute__((aligned(64))) int i00[16], i10[16];
    *(int16 *)i00 = r0 + x0; *(int16 *)i10 = r1 + x0;
    __attribute__((aligned(64))) ulong ga[16], gb[16];
    for (int l = 0; l < 16; ++l) {
        ga[l] = *(__global const ulong *)(D + i00[l]);
        gb[l] = *(__global const ulong *)(D + i10[l]);
    }
    const ulong8 a0 = *(ulong8 *)ga, a1 = *(ulong8 *)(ga + 8), b0 = *(ulong8 *)gb, b1 = *(ulong8 *)(gb + 8);
    SC_SPLIT_PAIRS(a0, a1, b0, b1);
#else
    __attribute__((aligned(64))) int i00[16], i01[16], i10[16], i11[16];
    *(int16 *)i00 = r0 + x0; *(int16 *)i01 = r0 + x1;
    *(int16 *)i10 = r1 + x0; *(int16 *)i11 = r1 + x1;
    __attribute__((aligned(64))) float g00[16], g01[16], g10[16], g11[16];
    for (int l = 0; l < 16; ++l) {
        g00[l] = D[i00[l]]; g01[l] = D[i01[l]]; g10[l] = D[i10[l]]; g11[l] = D[i11[l]];
    }
    const float16 d00 = *(float16 *)g00, d01 = *(float16 *)g01, d10 = *(float16 *)g10, d11 = *(float16 *)g11;
#endif
    const float16 d = (d00 + (d01 - d00) * fx) * ((float16)1.0f - fy) + (d10 + (d11 - d10) * fx) * fy;
    const float16 e = (float16)1.0f - d * (float16)inv_dmax;
    return (on != (int16)0 && e > z) ? e : z;
}

#ifdef SC_OCCLUSION
/* Lanes of 16 samples at (x, y) that count in the edge term: live, and off the image
 * or on a pixel whose care bit is set (the pixel nearest to the sample).  C: the
 * view's care bits [word][row], rows padded to rows16.  Scalar lookups. */
SC_INLINE SC_TARGET int16 sc_visible16(__global const uint *C, int W, int H, int rows16, float16 x, float16 y,
                                       int16 live) {
    const float16 Wm = (float16)((float)(W - 1)), Hm = (float16)((float)(H - 1)), z = (float16)0.0f;
    const int16 on = (x >= z) & (y >= z) & (x <= Wm) & (y <= Hm);
    const float16 h = (float16)0.5f;
    const float16 xc = x > z ? (x < Wm ? x : Wm) : z, yc = y > z ? (y < Hm ? y : Hm) : z;
    int16 xi = SC_TO_INT16(xc + h), yi = SC_TO_INT16(yc + h);
    xi = xi < (int16)(W - 1) ? xi : (int16)(W - 1);
    yi = yi < (int16)(H - 1) ? yi : (int16)(H - 1);
    __attribute__((aligned(64))) int ix[16], iy[16], bit[16];
    *(int16 *)ix = xi; *(int16 *)iy = yi;
    for (int l = 0; l < 16; ++l) bit[l] = (int)((C[(size_t)(ix[l] >> 5) * rows16 + iy[l]] >> (ix[l] & 31)) & 1u);
    const int16 seen = *(int16 *)bit != (int16)0;
    return live & (seen | !on);
}
#endif

/* bits [0, n) set, n in [0, 32] */
SC_INLINE SC_TARGET uint16 sc_low_bits(int16 n) {
    uint16 m = ((uint16)1u << as_uint16(n)) - (uint16)1u;
    return n >= (int16)32 ? (uint16)0xffffffffu : m;
}

/* The 32-bit masks of the spans [s, e) in the word of pixels [base, base + 32). */
SC_INLINE SC_TARGET uint16 sc_span_mask(int16 s, int16 e, int base) {
    int16 a = s - (int16)base, b = e - (int16)base;
    a = a < (int16)0 ? (int16)0 : a;
    b = b < (int16)0 ? (int16)0 : b;
#if defined(SC_HAVE_AVX512)
    /* VPSLLVD gives 0 for shift counts >= 32: ~0 << n are the bits [n, 32) */
    const int16 ones = (int16)(-1);
    return as_uint16(__builtin_ia32_psllv16si(ones, a) & ~__builtin_ia32_psllv16si(ones, b));
#elif defined(__clang__) && !defined(SC_PORTABLE) && defined(__AVX2__) && defined(__x86_64__)
    const int8 ones = (int8)(-1);           /* the same with AVX2's VPSLLVD, 8 lanes at a time */
    int16 r;
    r.lo = __builtin_ia32_psllv8si(ones, a.lo) & ~__builtin_ia32_psllv8si(ones, b.lo);
    r.hi = __builtin_ia32_psllv8si(ones, a.hi) & ~__builtin_ia32_psllv8si(ones, b.hi);
    return as_uint16(r);
#else
    a = a > (int16)32 ? (int16)32 : a;
    b = b > (int16)32 ? (int16)32 : b;
    return sc_low_bits(b) & ~sc_low_bits(a);
#endif
}

#define SC_F16(x) ((float16)(x))

/* The work of one (pose, view).  Where SC_TARGET names an instruction set (see
 * common.h) this is a function of its own: PoCL compiles its work-group
 * wrapper of the kernel for the default target, which would drop the attribute. */
SC_DEFINE_PROJECT16(sc_project16_t, SC_INLINE SC_TARGET)

#if defined(SC_HAVE_AVX512)
__attribute__((noinline)) SC_TARGET
#endif
void sc_score_one(__global const float *points, __constant float *cams, __global const uint *sil,
                  __global const float *edt, __constant float *ring,
                  __global float *terms, __local uint *band,
                  const int gid, const int n, const int views, const int W, const int H,
                  const int words, const int rows16, const float inv_dmax, const float near SC_KP_PARAMS
                  SC_OCC_PARAMS)
{
    /* view-major order: neighbouring work-items share one view's images in cache */
    const int v = gid / n, p = gid - v * n;
    const size_t pv = (size_t)p * views + v;
    __global const float *pk = points + (size_t)p * SC_SPHERES * 4;
    __global float *out = terms + pv * SC_TERMS;

    const float16 iota = (float16)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f,
                                   8.0f, 9.0f, 10.0f, 11.0f, 12.0f, 13.0f, 14.0f, 15.0f);
    const float16 zero = SC_F16(0.0f);

    /* ---- per-cone geometry, the 11 cones in the lanes of float16: proximal spheres
     * (2k) give disc 1, distal ones (2k + 1) disc 2; lanes 11..15: a dummy cone off
     * the image, never rasterised or sampled */
    __attribute__((aligned(64))) float sx[2][16], sy[2][16], sz[2][16], sr[2][16];
    for (int e = 0; e < 2; ++e) {
        for (int k = 0; k < 16; ++k) {
            const int s = 2 * (k < SC_PARTS ? k : 0) + e;
            sx[e][k] = pk[4 * s]; sy[e][k] = pk[4 * s + 1]; sz[e][k] = pk[4 * s + 2]; sr[e][k] = pk[4 * s + 3];
        }
    }
    float16 X1, Y1, R1, X2, Y2, R2;
    int16 ok1, ok2;
    __constant float *cam = cams + v * SC_CAM_STRIDE;
    sc_project16_t(cam, near, *(float16 *)sx[0], *(float16 *)sy[0], *(float16 *)sz[0], *(float16 *)sr[0],
                   &X1, &Y1, &R1, &ok1);
    sc_project16_t(cam, near, *(float16 *)sx[1], *(float16 *)sy[1], *(float16 *)sz[1], *(float16 *)sr[1],
                   &X2, &Y2, &R2, &ok2);
    const int16 real = iota < SC_F16((float)SC_PARTS);
    __attribute__((aligned(64))) int okv[16];
    *(int16 *)okv = ok1 & ok2;
    int valid = 1;
    for (int k = 0; k < SC_PARTS; ++k) valid &= okv[k] != 0;
    if (!valid) {
        for (int t = 0; t < SC_TERMS; ++t) out[t] = 0.0f;
        return;
    }
#ifdef SC_KEYPOINTS
    {
        /* the keypoints: points between two sphere centres, projected with their
         * tolerance as radius (sigma in px); lanes >= SC_KEYPOINTS have weight 0 */
        __attribute__((aligned(64))) float kx[16], ky[16], kz[16], kt[16], tu[16], tv[16], tw[16];
        __global const float *T = kp + (size_t)v * 64;
        for (int j = 0; j < 16; ++j) {
            const int jj = j < SC_KEYPOINTS ? j : 0;
            const int a = (int)kmap[4 * jj], b = (int)kmap[4 * jj + 1];
            const float t = kmap[4 * jj + 2];
            kx[j] = pk[4 * a] + t * (pk[4 * b] - pk[4 * a]);
            ky[j] = pk[4 * a + 1] + t * (pk[4 * b + 1] - pk[4 * a + 1]);
            kz[j] = pk[4 * a + 2] + t * (pk[4 * b + 2] - pk[4 * a + 2]);
            kt[j] = kmap[4 * jj + 3];
            tu[j] = T[4 * jj]; tv[j] = T[4 * jj + 1]; tw[j] = j < SC_KEYPOINTS ? T[4 * jj + 2] : 0.0f;
        }
        float16 KU, KV, KS;
        int16 kok;
        sc_project16_t(cam, near, *(float16 *)kx, *(float16 *)ky, *(float16 *)kz, *(float16 *)kt,
                       &KU, &KV, &KS, &kok);
        const float16 du = KU - *(float16 *)tu, dv = KV - *(float16 *)tv;
        const float16 s2 = kok ? KS * KS : SC_F16(1.0f);
        const float16 g = *(float16 *)tw / (SC_F16(1.0f) + (du * du + dv * dv) / s2);
        out[4] = sc_hsum16f(kok ? g : SC_F16(0.0f));
    }
#endif
    {
        const float16 off = SC_F16(-1.0e5f);
        X1 = real ? X1 : X1 + off; Y1 = real ? Y1 : Y1 + off; R1 = real ? R1 : SC_F16(1.0f);
        X2 = real ? X2 : off + SC_F16(10.0f); Y2 = real ? Y2 : Y2 + off; R2 = real ? R2 : SC_F16(1.0f);
    }
    __global const float *D = edt + (size_t)v * W * H;
    __attribute__((aligned(64))) float cx1[16], cy1[16], cr1[16], cx2[16], cy2[16], cr2[16];
    const float16 DX = X2 - X1, DY = Y2 - Y1;
    const float16 LEN = sc_sqrt16(DX * DX + DY * DY);
    const float16 DR = R1 - R2;
    const int16 HULL = LEN > (DR < zero ? -DR : DR) + SC_F16(1e-4f);
    /* one disc contains the other: keep the larger */
    {
        const int16 big2 = R2 > R1;
        const float16 nx1 = big2 ? X2 : X1, ny1 = big2 ? Y2 : Y1, nr1 = big2 ? R2 : R1;
        X1 = HULL ? X1 : nx1; Y1 = HULL ? Y1 : ny1; R1 = HULL ? R1 : nr1;
        X2 = HULL ? X2 : nx1; Y2 = HULL ? Y2 : ny1; R2 = HULL ? R2 : nr1;
    }
    const float16 ILEN = HULL ? SC_F16(1.0f) / LEN : zero;
    const float16 EX = DX * ILEN, EY = DY * ILEN, SA = DR * ILEN;
    const float16 CA2 = SC_F16(1.0f) - SA * SA;
    const float16 CA = sc_sqrt16(CA2 > zero ? CA2 : zero);
    /* outward unit normals m of the tangent lines m.p = m.c1 + r1 = m.c2 + r2:
     * m.e = (r1 - r2) / L = sa, m = sa e +- ca n with n = (-ey, ex) */
    const float16 MPX = SA * EX - CA * EY, MPY = SA * EY + CA * EX;
    const float16 MMX = SA * EX + CA * EY, MMY = SA * EY - CA * EX;
    /* the chords through the tangent points bound the axis coordinate e.p */
    const float16 E1 = X1 * EX + Y1 * EY + R1 * SA, E2 = X2 * EX + Y2 * EY + R2 * SA;
    /* tangent points: the edge-sample segments and the quadrilateral's vertices */
    const float16 PX1 = X1 + R1 * MPX, PY1 = Y1 + R1 * MPY, PX2 = X2 + R2 * MPX, PY2 = Y2 + R2 * MPY;
    const float16 QX1 = X1 + R1 * MMX, QY1 = Y1 + R1 * MMY, QX2 = X2 + R2 * MMX, QY2 = Y2 + R2 * MMY;
    __attribute__((aligned(64))) float hi_i[4][16], hi_s[4][16], lo_i[4][16], lo_s[4][16];
    __attribute__((aligned(64))) float qyl[16], qyh[16], qy0[16], qy1[16], c1l[16], c1h[16], c2l[16], c2h[16];
    __attribute__((aligned(64))) int quad[16], ry0[16], ry1[16], rx0[16], rx1[16];
    {
        /* half-plane a x + b y <= c as an x-bound linear in y, or a row limit */
        float16 QYL = SC_F16(-SC_BIG), QYH = SC_F16(SC_BIG);
        for (int e = 0; e < 4; ++e) {
            const float16 a = e == 0 ? MPX : e == 1 ? MMX : e == 2 ? -EX : EX;
            const float16 b = e == 0 ? MPY : e == 1 ? MMY : e == 2 ? -EY : EY;
            const float16 c = e == 0 ? MPX * X1 + MPY * Y1 + R1 : e == 1 ? MMX * X1 + MMY * Y1 + R1 : e == 2 ? -E1 : E2;
            const int16 up = a > SC_F16(1e-6f), dn = a < SC_F16(-1e-6f), flat = !up && !dn;
            const float16 ia = SC_F16(1.0f) / (flat ? SC_F16(1.0f) : a);
            const float16 ci = c * ia, si = -b * ia;
            *(float16 *)hi_i[e] = up ? ci : SC_F16(SC_BIG);  *(float16 *)hi_s[e] = up ? si : zero;
            *(float16 *)lo_i[e] = dn ? ci : SC_F16(-SC_BIG); *(float16 *)lo_s[e] = dn ? si : zero;
            /* horizontal edge: b y <= c */
            const float16 cb = c / (b != zero ? b : SC_F16(1.0f));
            QYH = (flat && b > zero && cb < QYH) ? cb : QYH;
            QYL = (flat && b < zero && cb > QYL) ? cb : QYL;
            QYL = (flat && b == zero && c < zero) ? SC_F16(SC_BIG) : QYL;
        }
        *(float16 *)qyl = QYL; *(float16 *)qyh = QYH;
        float16 a = PY1 < PY2 ? PY1 : PY2, b = QY1 < QY2 ? QY1 : QY2;
        *(float16 *)qy0 = (a < b ? a : b) - SC_F16(1.0f);
        a = PY1 > PY2 ? PY1 : PY2; b = QY1 > QY2 ? QY1 : QY2;
        *(float16 *)qy1 = (a > b ? a : b) + SC_F16(1.0f);
        *(int16 *)quad = HULL;
        /* rows of the caps, the parts of the discs beyond their chords: the hull is
         * cap 1, the quadrilateral and cap 2, so a row that meets neither cap has the
         * quadrilateral's span.  A cap's rows reach its chord's ends and the disc's
         * lowest / highest point where that lies beyond the chord (1 row margin).
         * Seen end-on the hull is disc 1 alone. */
        const float16 one = SC_F16(1.0f);
        a = PY1 < QY1 ? PY1 : QY1; b = PY1 > QY1 ? PY1 : QY1;
        a = (EY + SA > zero && Y1 - R1 < a) ? Y1 - R1 : a;
        b = (EY < SA && Y1 + R1 > b) ? Y1 + R1 : b;
        *(float16 *)c1l = HULL ? a - one : Y1 - R1 - one;
        *(float16 *)c1h = HULL ? b + one : Y1 + R1 + one;
        a = PY2 < QY2 ? PY2 : QY2; b = PY2 > QY2 ? PY2 : QY2;
        a = (EY + SA < zero && Y2 - R2 < a) ? Y2 - R2 : a;
        b = (EY > SA && Y2 + R2 > b) ? Y2 + R2 : b;
        *(float16 *)c2l = HULL ? a - one : SC_F16(SC_BIG);
        *(float16 *)c2h = HULL ? b + one : SC_F16(-SC_BIG);
    }
    /* rows / columns whose pixel centres may be covered, clamped to the image */
    int uy0, uy1, ux0, ux1;
    {
        const float16 ylo = (Y1 - R1 < Y2 - R2) ? Y1 - R1 : Y2 - R2, yhi = (Y1 + R1 > Y2 + R2) ? Y1 + R1 : Y2 + R2;
        const float16 xlo = (X1 - R1 < X2 - R2) ? X1 - R1 : X2 - R2, xhi = (X1 + R1 > X2 + R2) ? X1 + R1 : X2 + R2;
        const float16 Hm = SC_F16((float)(H - 1)), Wm = SC_F16((float)(W - 1));
        /* clamped to [-1, size] first: the float to int conversion stays in range */
        const float16 fy0 = ylo > zero ? (ylo < Hm + 1.0f ? ylo : Hm + 1.0f) : zero;
        const float16 fy1 = yhi < Hm ? (yhi > SC_F16(-1.0f) ? yhi : SC_F16(-1.0f)) : Hm;
        const float16 fx0 = xlo > zero ? (xlo < Wm + 1.0f ? xlo : Wm + 1.0f) : zero;
        const float16 fx1 = xhi < Wm ? (xhi > SC_F16(-1.0f) ? xhi : SC_F16(-1.0f)) : Wm;
        /* floor of values >= -1: truncation, one less below 0 */
        int16 a0 = SC_TO_INT16(fy0), a1 = SC_TO_INT16(fy1), b0 = SC_TO_INT16(fx0), b1 = SC_TO_INT16(fx1);
        a1 = fy1 < zero ? (int16)(-1) : a1;
        b1 = fx1 < zero ? (int16)(-1) : b1;
        const int16 live = iota < SC_F16((float)SC_PARTS) && a0 <= a1 && b0 <= b1;
        a0 = live ? a0 : (int16)1; a1 = live ? a1 : (int16)0;
        *(int16 *)ry0 = a0; *(int16 *)ry1 = a1; *(int16 *)rx0 = b0; *(int16 *)rx1 = b1;
        uy0 = sc_hmin16(live ? a0 : (int16)H); uy1 = sc_hmax16(live ? a1 : (int16)(-1));
        ux0 = sc_hmin16(live ? b0 : (int16)W); ux1 = sc_hmax16(live ? b1 : (int16)(-1));
    }
    __attribute__((aligned(64))) float sx1[16], sy1[16], sx2[16], sy2[16], sx3[16], sy3[16], sx4[16], sy4[16];
    *(float16 *)cx1 = X1; *(float16 *)cy1 = Y1; *(float16 *)cr1 = R1;
    *(float16 *)cx2 = X2; *(float16 *)cy2 = Y2; *(float16 *)cr2 = R2;
    *(float16 *)sx1 = PX1; *(float16 *)sy1 = PY1; *(float16 *)sx2 = PX2 - PX1; *(float16 *)sy2 = PY2 - PY1;
    *(float16 *)sx3 = QX1; *(float16 *)sy3 = QY1; *(float16 *)sx4 = QX2 - QX1; *(float16 *)sy4 = QY2 - QY1;

    /* ---- edge samples, cone by cone, 16 samples at a time */
    float16 esum = zero;
#ifdef SC_OCCLUSION
    __global const uint *C = care + (size_t)v * words * rows16;
    int16 ecount = (int16)0;
#endif
    const float inv_s = 1.0f / (float)SC_SAMPLES;
#ifndef SC_NO_EDGE
    for (int k = 0; k < SC_PARTS; ++k) {
        for (int j0 = 0; j0 < 2 * SC_SAMPLES; j0 += 16) {
            const float16 jf = SC_F16((float)j0) + iota;
            const int16 live = jf < SC_F16((float)(2 * SC_SAMPLES));
            float16 px, py;
            if (quad[k]) {      /* along the two outer tangent segments */
                const int16 onq = jf >= SC_F16((float)SC_SAMPLES);
                const float16 t = ((onq ? jf - SC_F16((float)SC_SAMPLES) : jf) + SC_F16(0.5f)) * SC_F16(inv_s);
                px = onq ? SC_F16(sx3[k]) + SC_F16(sx4[k]) * t : SC_F16(sx1[k]) + SC_F16(sx2[k]) * t;
                py = onq ? SC_F16(sy3[k]) + SC_F16(sy4[k]) * t : SC_F16(sy1[k]) + SC_F16(sy2[k]) * t;
            } else {            /* seen end-on: on the larger circle */
                __attribute__((aligned(64))) float rx[16], ryy[16];
                for (int l = 0; l < 16; ++l) {
                    const int j = j0 + l < 2 * SC_SAMPLES ? j0 + l : 0;
                    rx[l] = ring[2 * j]; ryy[l] = ring[2 * j + 1];
                }
                px = SC_F16(cx1[k]) + SC_F16(cr1[k]) * *(float16 *)rx;
                py = SC_F16(cy1[k]) + SC_F16(cr1[k]) * *(float16 *)ryy;
            }
#ifdef SC_OCCLUSION
            const int16 seen = sc_visible16(C, W, H, rows16, px, py, live);
            esum += seen ? sc_edge16(D, W, H, px, py, inv_dmax, live) : zero;
            ecount -= seen;       /* true lanes are -1 */
#else
            esum += sc_edge16(D, W, H, px, py, inv_dmax, live);
#endif
        }
    }
#endif

    uint area = 0, inter = 0;
#ifdef SC_NO_RASTER
    if (0) {
#else
    if (uy0 <= uy1) {
#endif
        const int w0 = ux0 >> 5, w1 = ux1 >> 5, nw = w1 - w0 + 1;
        const float Wf = (float)W, Wm1 = (float)(W - 1), Hf = (float)H;
        for (int yb = uy0 & ~15; yb <= uy1; yb += SC_BAND) {
            const int ye = SC_MIN(yb + SC_BAND, rows16);
            /* the 16-row blocks any cone can touch in this band */
            const int r0 = 0, r1 = SC_MIN(ye, (uy1 | 15) + 1) - yb;
            for (int w = 0; w < nw; ++w) {
                __local uint *M = band + w * SC_BAND;
                for (int r = r0; r < r1; r += 16) *(__local uint16 *)(M + r) = (uint16)0u;
            }
            for (int k = 0; k < SC_PARTS; ++k) {
                const int ya = SC_MAX(ry0[k], yb), yz = SC_MIN(ry1[k], ye - 1);
                if (ya > yz) continue;
                const float x1 = cx1[k], y1 = cy1[k], ar1 = cr1[k], rr1 = ar1 * ar1;
                const float x2 = cx2[k], y2 = cy2[k], ar2 = cr2[k], rr2 = ar2 * ar2;
                for (int y0 = ya & ~15; y0 <= yz; y0 += 16) {
                    const float16 y = (float16)((float)y0) + iota;
                    float16 lo = (float16)SC_BIG, hi = (float16)(-SC_BIG);
                    const float yf0 = (float)y0, yf1 = (float)(y0 + 15);
                    /* a disc only matters for the blocks its cap reaches */
                    if (yf1 >= c1l[k] && yf0 <= c1h[k]) {
                        float16 d1 = y - (float16)y1;
                        float16 h1 = (float16)rr1 - d1 * d1;
                        float16 s1 = sc_sqrt16(h1 > (float16)0.0f ? h1 : (float16)0.0f);
                        lo = h1 >= (float16)0.0f ? (float16)x1 - s1 : lo;
                        hi = h1 >= (float16)0.0f ? (float16)x1 + s1 : hi;
                    }
                    if (yf1 >= c2l[k] && yf0 <= c2h[k]) {
                        float16 d2 = y - (float16)y2;
                        float16 h2 = (float16)rr2 - d2 * d2;
                        float16 s2 = sc_sqrt16(h2 > (float16)0.0f ? h2 : (float16)0.0f);
                        float16 l2 = (float16)x2 - s2, u2 = (float16)x2 + s2;
                        lo = (h2 >= (float16)0.0f && l2 < lo) ? l2 : lo;
                        hi = (h2 >= (float16)0.0f && u2 > hi) ? u2 : hi;
                    }
                    /* the quadrilateral only for the blocks its vertex rows reach */
                    if (quad[k] && yf1 >= qy0[k] && yf0 <= qy1[k]) {
                        float16 qhi = (float16)hi_i[0][k] + (float16)hi_s[0][k] * y;
                        float16 qlo = (float16)lo_i[0][k] + (float16)lo_s[0][k] * y;
                        for (int e = 1; e < 4; ++e) {
                            const float16 th = (float16)hi_i[e][k] + (float16)hi_s[e][k] * y;
                            const float16 tl = (float16)lo_i[e][k] + (float16)lo_s[e][k] * y;
                            qhi = th < qhi ? th : qhi;
                            qlo = tl > qlo ? tl : qlo;
                        }
                        int16 qin = qlo <= qhi && y >= (float16)qyl[k] && y <= (float16)qyh[k];
                        lo = (qin && qlo < lo) ? qlo : lo;
                        hi = (qin && qhi > hi) ? qhi : hi;
                    }
                    /* covered x: ceil(lo) <= x <= floor(hi), clamped to [0, W); rows >= H empty */
                    float16 lc = lo > (float16)0.0f ? lo : (float16)0.0f;
                    lc = lc < (float16)Wf ? lc : (float16)Wf;
                    float16 hc = hi < (float16)Wm1 ? hi : (float16)Wm1;
                    hc = hc > (float16)(-1.0f) && y < (float16)Hf ? hc : (float16)(-1.0f);
#if defined(SC_HAVE_AVX512)
                    /* ceil and convert in one VCVTPS2DQ rounding up ({ru-sae}) */
                    const int16 s = __builtin_ia32_cvtps2dq512_mask(lc, (int16)0, (ushort)0xffff, 0x0A);
#else
                    int16 s = SC_TO_INT16(lc);
                    s = SC_TO_FLOAT16(s) < lc ? s + (int16)1 : s;
#endif
                    int16 e = SC_TO_INT16(hc + (float16)1.0f);
                    /* the words these 16 rows touch */
                    const int wa = rx0[k] >> 5, wb = rx1[k] >> 5;
                    __local uint *row = band + (y0 - yb);
                    for (int w = wa; w <= wb; ++w) {
                        const uint16 m = sc_span_mask(s, e, 32 * w);
                        __local uint16 *dst = (__local uint16 *)(row + (w - w0) * SC_BAND);
                        *dst |= m;
                    }
                }
            }
            uint16 ca = (uint16)0u, ci = (uint16)0u;
            for (int w = 0; w < nw; ++w) {
                __local const uint *M = band + w * SC_BAND;
                __global const uint *S = sil + ((size_t)(v * words + w0 + w)) * rows16 + yb;
#ifdef SC_OCCLUSION
                __global const uint *K = care + ((size_t)(v * words + w0 + w)) * rows16 + yb;
#endif
                for (int r = r0; r < r1; r += 16) {
                    const uint16 m = *(__local const uint16 *)(M + r);
                    const uint16 sv = *(__global const uint16 *)(S + r);
#ifdef SC_OCCLUSION
                    ca += sc_popcount16(m & *(__global const uint16 *)(K + r));
#else
                    ca += sc_popcount16(m);
#endif
                    ci += sc_popcount16(m & sv);
                }
            }
            area += sc_hsum16u(ca); inter += sc_hsum16u(ci);
        }
    }
    out[0] = (float)area;
    out[1] = (float)inter;
#ifdef SC_OCCLUSION
    {
        /* every sample seen: the very division of the build without occlusion (with
         * -cl-fast-relaxed-math a constant divisor may become a multiplication) */
        const int seen = (int)sc_hsum16u(as_uint16(ecount)), all = 2 * SC_PARTS * SC_SAMPLES;
        const float es = sc_hsum16f(esum);
        out[2] = seen == all ? es / (float)(2 * SC_PARTS * SC_SAMPLES) : seen > 0 ? es / (float)seen : 0.0f;
    }
#else
    out[2] = sc_hsum16f(esum) / (float)(2 * SC_PARTS * SC_SAMPLES);
#endif
    out[3] = 1.0f;
}

__kernel void score(__global const float *points, __constant float *cams, __global const uint *sil,
                    __global const float *edt, __constant float *ring,
                    __global float *terms, __local uint *band,
                    const int n, const int views, const int W, const int H,
                    const int words, const int rows16, const float inv_dmax, const float near SC_KP_PARAMS
                    SC_OCC_PARAMS SC_GRP_PARAMS)
{
    const int gid = get_global_id(0);
    if (gid >= n * views) return;
#ifdef SC_GROUPS
    {
        /* this pose's person: their silhouette, care bits, edge distances and keypoints */
        __constant int *o = slots + 4 * group[gid - (gid / n) * n];
        sil += o[0];
        edt += o[1];
#ifdef SC_OCCLUSION
        care += o[0];
#endif
#ifdef SC_KEYPOINTS
        kp += o[2];
#endif
    }
#endif
    sc_score_one(points, cams, sil, edt, ring, terms, band, gid, n, views, W, H, words, rows16, inv_dmax, near
                 SC_KP_ARGS SC_OCC_ARGS);
}
