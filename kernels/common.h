/* swarmcap kernels: shared definitions (plain OpenCL C 1.2).
 *
 * PoCL turns OpenCL builtins (sqrt, floor, popcount, min, ...) into real
 * function calls that stop the loop vectoriser; with clang we use the clang
 * builtins instead, elsewhere the portable OpenCL builtins.  Never take a
 * square root of a float16: PoCL 3.0 aborts the process on it.  Define
 * SC_PORTABLE to use the portable builtins with clang too.
 */
#ifndef SWARMCAP_COMMON_H
#define SWARMCAP_COMMON_H

/* 16-wide vectors are passed between always-inline helpers, never across a real
 * call boundary, so clang's note that they change the x86 ABI without AVX-512
 * (-Wpsabi) does not apply. */
#if defined(__clang__)
#pragma clang diagnostic ignored "-Wpsabi"
#endif

#if defined(__clang__) && !defined(SC_PORTABLE)
#define SC_INLINE inline __attribute__((always_inline))
#define SC_SQRTF(x) __builtin_sqrtf(x)
#define SC_POPCOUNT(x) __builtin_popcount(x)
#else
#define SC_INLINE inline
#define SC_SQRTF(x) sqrt(x)
#define SC_POPCOUNT(x) popcount(x)
#endif

/* SC_X86_AVX512 (set by the host only for PoCL on an x86-64 CPU that has
 * AVX-512 F/BW/VL/DQ; SC_X86_VPOPCNT where it also has AVX512_VPOPCNTDQ): the
 * vector code of raster.cl is compiled for AVX-512 through a function target
 * attribute, since PoCL's LLVM 14 may not know the host CPU and then targets
 * AVX2 only.  Never set it for a CPU without these features. */
#if defined(__clang__) && !defined(SC_PORTABLE) && defined(SC_X86_AVX512) && defined(__x86_64__)
#define SC_HAVE_AVX512 1
#if defined(SC_X86_VPOPCNT)
#define SC_HAVE_VPOPCNT 1
#define SC_TARGET __attribute__((target("avx512f,avx512vl,avx512bw,avx512dq,avx512vpopcntdq"), min_vector_width(512)))
#else
#define SC_TARGET __attribute__((target("avx512f,avx512vl,avx512bw,avx512dq"), min_vector_width(512)))
#endif
#else
#define SC_TARGET
#endif

#define SC_MIN(a, b) ((a) < (b) ? (a) : (b))
#define SC_MAX(a, b) ((a) > (b) ? (a) : (b))
#define SC_BIG 1.0e30f

/* Number of spheres (cone end points) and cones of the body model. */
#define SC_PARTS 11
#define SC_SPHERES 22

/* Per-pose input of the kinematics kernel: root x, y, z (mm), then cos and sin
 * of the 24 signed joint angles in pose-vector order (dof 3 .. 26), padding. */
#define SC_POSE_STRIDE 52

/* Per-view camera record (floats): R row-major (9), t (3, mm), fx, fy, cx, cy,
 * k1, k2, p1, p2, k3, f_mean, width, height. */
#define SC_CAM_STRIDE 24

/* Body record (floats): the 10 lengths (body.LENGTH_KEYS order), then the
 * 22 sphere radii (mm, parts in PART_NAMES order, proximal then distal). */
#define SC_BODY_LENGTHS 0
#define SC_BODY_RADII 10
#define SC_BODY_STRIDE 32

#endif
