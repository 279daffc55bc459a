/* SPDX-License-Identifier: Apache-2.0 (the scdd core; see LICENSE) */
/* scdd: real-time dynamics of elastic parallel robots. The hand-written core API.
 *
 * Scalar type, error codes, and the small fixed-size dense linear algebra, integrator and
 * Baumgarte helpers that the generated robot code calls. Everything works on caller-owned
 * memory: no heap, no stdio, no global mutable state. Matrices are row-major.
 */
#ifndef SCDD_SCDD_H
#define SCDD_SCDD_H

#include <math.h>
#include <stdint.h>
#include <string.h>

#ifdef __cplusplus
extern "C" {
#endif

/* a helper that the kernels call at many joint angles, inlined even where the compiler's size
 * heuristics would call it: on x86-64 a call clobbers every floating-point register, so the
 * kernel spills what it holds around each call (measured, FIVE-BAR n_ek = 8, -O3: 4% of the
 * instructions of a forward call) */
#if defined(__GNUC__)
#define SCDD_ALWAYS_INLINE static inline __attribute__((always_inline))
#else
#define SCDD_ALWAYS_INLINE static inline
#endif

/* the angle below which SCDD_SINCOS_TINY takes its short series: 2^-7 rad (0.45 degrees) */
#define SCDD_TINY_ANGLE 7.8125e-3
#define SCDD_TINY_ANGLE_F 7.8125e-3f

#ifdef SCDD_USE_FLOAT
typedef float scdd_real;
#define SCDD_SIN(x) sinf(x)
#define SCDD_COS(x) cosf(x)
/* both of one angle: the kernels call this once per joint angle. Float: one argument reduction
 * for both (scdd_sincosf, within 1.5 ulp for |x| <= 4 pi, 2 up to 201, test_sincos.py; newlib's sinf and cosf reduce twice);
 * -DSCDD_LIBM_SINCOS for libm's sinf and cosf */
#ifdef SCDD_LIBM_SINCOS
#define SCDD_SINCOS(x, s, c) (*(s) = sinf(x), *(c) = cosf(x))
#define SCDD_SINCOS_SMALL(x, s, c) (*(s) = sinf(x), *(c) = cosf(x))
#define SCDD_SINCOS_TINY(x, s, c) (*(s) = sinf(x), *(c) = cosf(x))
#else
#define SCDD_SINCOS(x, s, c) scdd_sincosf((x), (s), (c))
#define SCDD_SINCOS_SMALL(x, s, c) scdd_sincosf_small((x), (s), (c))
#define SCDD_SINCOS_TINY(x, s, c) scdd_sincosf_tiny((x), (s), (c))
#endif
/* SCDD_SINCOS without branches for |x| <= SCDD_SINCOS_LANE_MAX (forward_batch's blocks check the
 * range per block): the same results */
#ifdef SCDD_LIBM_SINCOS
#define SCDD_SINCOS_LANE(x, s, c) (*(s) = sinf(x), *(c) = cosf(x))
#define SCDD_SINCOS_TINY_LANE(x, s, c) (*(s) = sinf(x), *(c) = cosf(x))
#define SCDD_SINCOS_LANE_MAX HUGE_VALF
#else
#define SCDD_SINCOS_LANE(x, s, c) scdd_sincosf_lane((x), (s), (c))
#define SCDD_SINCOS_TINY_LANE(x, s, c) scdd_sincosf_tiny_lane((x), (s), (c))
#define SCDD_SINCOS_LANE_MAX 201.0f
#endif
#define SCDD_SQRT(x) sqrtf(x)
#define SCDD_FABS(x) fabsf(x)
/* relative pivot below which a factorization reports SCDD_ERR_SINGULAR */
#define SCDD_SINGULAR_TOL ((scdd_real)1e-6)
#define SCDD_EPS ((scdd_real)1.1920929e-07)
#else
typedef double scdd_real;
#define SCDD_SIN(x) sin(x)
#define SCDD_COS(x) cos(x)
/* both of one angle: scdd_sincos, inline, one argument reduction for both (within 1 ulp,
 * test_sincos.py); -DSCDD_LIBM_SINCOS for libm's sin and cos (gcc merges them into one sincos
 * call where libm has it) */
#ifdef SCDD_LIBM_SINCOS
#define SCDD_SINCOS(x, s, c) (*(s) = sin(x), *(c) = cos(x))
#define SCDD_SINCOS_SMALL(x, s, c) (*(s) = sin(x), *(c) = cos(x))
#define SCDD_SINCOS_TINY(x, s, c) (*(s) = sin(x), *(c) = cos(x))
#else
#define SCDD_SINCOS(x, s, c) scdd_sincos((x), (s), (c))
#define SCDD_SINCOS_SMALL(x, s, c) scdd_sincos_small((x), (s), (c))
#define SCDD_SINCOS_TINY(x, s, c) scdd_sincos_tiny((x), (s), (c))
#endif
/* SCDD_SINCOS without branches for |x| <= SCDD_SINCOS_LANE_MAX (forward_batch's blocks check the
 * range per block): the same results */
#ifdef SCDD_LIBM_SINCOS
#define SCDD_SINCOS_LANE(x, s, c) (*(s) = sin(x), *(c) = cos(x))
#define SCDD_SINCOS_TINY_LANE(x, s, c) (*(s) = sin(x), *(c) = cos(x))
#define SCDD_SINCOS_LANE_MAX HUGE_VAL
#else
#define SCDD_SINCOS_LANE(x, s, c) scdd_sincos_lane((x), (s), (c))
#define SCDD_SINCOS_TINY_LANE(x, s, c) scdd_sincos_tiny_lane((x), (s), (c))
#define SCDD_SINCOS_LANE_MAX 8.0e5
#endif
#define SCDD_SQRT(x) sqrt(x)
#define SCDD_FABS(x) fabs(x)
#define SCDD_SINGULAR_TOL ((scdd_real)1e-12)
#define SCDD_EPS ((scdd_real)2.220446049250313e-16)
#endif
/* a literal in the scalar type */
#define SCDD_C(x) ((scdd_real)(x))

/* Error codes: 0 is success, every failure is a negative code with a message. */
typedef enum {
    SCDD_OK = 0,
    SCDD_ERR_NULL = -1,              /* a required pointer argument is NULL */
    SCDD_ERR_NONFINITE_INPUT = -2,   /* NaN or infinity in q, qd, tau or a parameter */
    SCDD_ERR_NOT_POSITIVE_DEFINITE = -3, /* an inertia matrix is not positive definite */
    SCDD_ERR_SINGULAR = -4,          /* singular configuration: a closure or coupling matrix */
    SCDD_ERR_CLOSURE = -5,           /* the closure cannot be satisfied: Newton did not converge */
    SCDD_ERR_BAD_ARGUMENT = -6,      /* unknown method, step size <= 0, bad size or count */
    SCDD_ERR_NONFINITE_RESULT = -7,  /* the result overflowed to NaN or infinity */
    SCDD_ERR_STEP_UNSTABLE = -8,     /* step above the robot's largest stable step (<ROBOT>_H_MAX_*) */
    SCDD_ERR_OUTSIDE_MODEL = -9,     /* a step's result left the model: closure error or spring
                                      * deflection beyond the bounds of the description */
    SCDD_ERR_BAD_PARAMETER = -10     /* a parameter outside its physical range (negative mass or
                                      * stiffness, ...): <robot>_check_params_at names it */
} scdd_status;
#define SCDD_ERROR_COUNT 11

/* warning bits recorded in a robot's data struct by the hot loop (never fatal) */
#define SCDD_WARN_PASSIVE_SINGULAR 1u /* passive-joint closure Jacobian singular (rigid mode lost) */
#define SCDD_WARN_PAPER_NOT_CONVERGED 2u /* chapter loop: last sweep still changed the result */
/* the caller's configuration does not close: its closure error passes <ROBOT>_VALID_CLOSURE
 * (forward, inverse, jacobian; the results are those of the model at that state, e.g. Baumgarte
 * pulling it back, or of the configuration Newton closes it to: assemble it from q_ae first) */
#define SCDD_WARN_CLOSURE_ERROR 4u

/* Methods of direct dynamics and integrators (same numbering in every generated robot). */
typedef enum {
    SCDD_METHOD_SCDD = 0,       /* SCDD, exact per-chain form (default) */
    SCDD_METHOD_SCDD_PAPER = 1, /* SCDD, the chapter's loop with k sweeps */
    SCDD_METHOD_LDA = 2,        /* Lagrange-D'Alembert dense reference (26) */
    SCDD_METHOD_KKT = 3         /* Lagrange equations of the first type, one KKT solve */
} scdd_method;
#define SCDD_METHOD_COUNT 4

typedef enum {
    SCDD_INTEGRATOR_RK4 = 0,            /* classical explicit Runge-Kutta, 4th order */
    SCDD_INTEGRATOR_SEMI_IMPLICIT_EULER = 1 /* symplectic Euler: qd += h qdd(q, qd); q += h qd */
} scdd_integrator;

/* Forms of inverse dynamics (the chapter's equation numbers). */
typedef enum {
    SCDD_INVERSE_TREE = 17,   /* tree torques by RNEA, mapped to the independent coordinates by W^T */
    SCDD_INVERSE_COMPACT = 20 /* the compact form M_c qdd_ae + ... */
} scdd_inverse_form;

/* The core's functions carry their precision in the linker's name, as CMSIS-DSP's _f32 and _f64
 * do: scdd_chol is scdd_chol_f32 in a float build and scdd_chol_f64 in a double one. Code spells
 * the plain names (these macros rename them), so a firmware can link a float robot and a double
 * robot with both cores, each robot calling its own; a robot built for one precision and linked
 * only with the other's core fails to link (an undefined scdd_*_f32 or _f64), never runs on the
 * wrong scalar type. SCDD_PRECISION_SUFFIX is the suffix (a string) of this build. */
#ifdef SCDD_USE_FLOAT
#define SCDD_CORE_NAME(name) name##_f32
#define SCDD_PRECISION_SUFFIX "_f32"
#else
#define SCDD_CORE_NAME(name) name##_f64
#define SCDD_PRECISION_SUFFIX "_f64"
#endif
#define scdd_error_message SCDD_CORE_NAME(scdd_error_message)
#define scdd_all_finite SCDD_CORE_NAME(scdd_all_finite)
#define scdd_chol SCDD_CORE_NAME(scdd_chol)
#define scdd_chol_solve SCDD_CORE_NAME(scdd_chol_solve)
#define scdd_ldlt SCDD_CORE_NAME(scdd_ldlt)
#define scdd_ldlt_solve SCDD_CORE_NAME(scdd_ldlt_solve)
#define scdd_lu SCDD_CORE_NAME(scdd_lu)
#define scdd_lu_solve SCDD_CORE_NAME(scdd_lu_solve)
#define scdd_lu_solve_transposed SCDD_CORE_NAME(scdd_lu_solve_transposed)
#define scdd_axpy SCDD_CORE_NAME(scdd_axpy)
#define scdd_baumgarte_target SCDD_CORE_NAME(scdd_baumgarte_target)
#define scdd_baumgarte_default_gains SCDD_CORE_NAME(scdd_baumgarte_default_gains)
#define scdd_add_compensated SCDD_CORE_NAME(scdd_add_compensated)

/* Message for an error code (a static string; unknown codes get a generic message). */
const char *scdd_error_message(int code);

/* 1 if all n entries of x are finite, else 0. */
int scdd_all_finite(const scdd_real *x, int n);

/* scdd_all_finite inline, by its arithmetic: x * 0 is 0 for every finite x and NaN for an
 * infinity or a NaN, one comparison of the sum (the form that vectorizes across the rows of
 * forward_batch's blocks, and the float build's scdd_finite_n) */
static inline int scdd_finite_fp_n(const scdd_real *x, int n)
{
    int k;
    scdd_real s = SCDD_C(0.0);
    for (k = 0; k < n; ++k) {
        s += x[k] * SCDD_C(0.0);
    }
    return s == s;
}

/* scdd_all_finite inline, for a size the caller knows (the generated code's fixed sizes). Double,
 * on the bits: an entry is an infinity or a NaN when its exponent field is all ones, and then
 * adding 1 to that field carries into the sign bit; one OR of all such sums tests them all,
 * integer operations that a compiler vectorizes (two entries per SSE2 instruction). Float (the
 * Cortex-M4F has no vector unit): scdd_finite_fp_n, a loop (measured on the Cortex-M4F,
 * FIVE-BAR: written out it takes 50 instructions off a forward call and 100 off an RK4 step, and
 * costs the HEXA 2.7 kB of flash). */
static inline int scdd_finite_n(const scdd_real *x, int n)
{
#ifdef SCDD_USE_FLOAT
    return scdd_finite_fp_n(x, n);
#else
    uint64_t acc = 0, u;
    int k;
    for (k = 0; k < n; ++k) {
        memcpy(&u, x + k, sizeof u);
        acc |= (u & UINT64_C(0x7ff0000000000000)) + UINT64_C(0x0010000000000000);
    }
    return (int)(1u ^ (unsigned)(acc >> 63));
#endif
}

#ifdef SCDD_USE_FLOAT
/* the sine and cosine of r on [-pi/4, pi/4]: musl's __sindf and __cosdf polynomials in float */
static inline void scdd__sincosf_poly(float r, float *sn, float *cs)
{
    static const float S1 = -1.66666666416265235595e-01f, S2 = 8.3333293858894631756e-03f,
                       S3 = -1.98393348360966317347e-04f, S4 = 2.7183114939898219064e-06f;
    static const float C0 = -4.99999997251031003120e-01f, C1 = 4.16666233237390631894e-02f,
                       C2 = -1.38867637746099294692e-03f, C3 = 2.43904487962774090654e-05f;
    const float r2 = r * r;
    *sn = r + r * r2 * (S1 + r2 * (S2 + r2 * (S3 + r2 * S4)));
    *cs = 1.0f + r2 * (C0 + r2 * (C1 + r2 * (C2 + r2 * C3)));
}

/* *s = sin(x), *c = cos(x) in float with one argument reduction (Cody-Waite in three parts of
 * pi/2 for |x| <= 201, polynomials on [-pi/4, pi/4]); beyond, and for NaN or infinity, libm's
 * sinf and cosf. Inline: the kernels call it once per joint angle. */
/* pi/2 in three parts (fdlibm's e_rem_pio2f.c): the first two have 17 significant bits, so
 * k * part is exact for |k| <= 128; the minimax polynomials on [-pi/4, pi/4] are musl's
 * __sindf and __cosdf (errors below 2^-37 and 2^-34), evaluated in float. */
static inline void scdd_sincosf(float x, float *s, float *c)
{
    static const float PIO2_1 = 1.5707855225e+00f;  /* 0x3fc90f80 */
    static const float PIO2_2 = 1.0804273188e-05f;  /* 0x37354400 */
    static const float PIO2_2T = 6.0770999344e-11f; /* 0x2e85a308 */
    static const float INV_PIO2 = 6.3661977236e-01f;
    float fk, r, sn, cs;
    int k;
    if (!(fabsf(x) <= 201.0f)) {
        *s = sinf(x);
        *c = cosf(x);
        return;
    }
    k = (int)(x * INV_PIO2 + (x >= 0.0f ? 0.5f : -0.5f));
    fk = (float)k;
    r = (x - fk * PIO2_1) - fk * PIO2_2;
    r -= fk * PIO2_2T;
    scdd__sincosf_poly(r, &sn, &cs);
    switch (k & 3) {
    case 0:
        *s = sn;
        *c = cs;
        break;
    case 1:
        *s = cs;
        *c = -sn;
        break;
    case 2:
        *s = -sn;
        *c = -cs;
        break;
    default:
        *s = -cs;
        *c = sn;
        break;
    }
}

/* scdd_sincosf of an angle that is small by design (the kernels use it for the deflection of an
 * elastic joint, SCDD_SINCOS_SMALL): for |x| <= 0.785 the reduction gives k = 0 and r = x
 * exactly, so it is skipped; the same bits as scdd_sincosf for every x */
static inline void scdd_sincosf_small(float x, float *s, float *c)
{
    if (!(fabsf(x) <= 0.785f)) {
        scdd_sincosf(x, s, c);
        return;
    }
    scdd__sincosf_poly(x, s, c);
}

/* the sine and cosine of a tiny angle, |x| <= SCDD_TINY_ANGLE_F (2^-7 rad): the Taylor series to
 * x^3 and x^2 (the first terms left out are below 2^-32 relative to the result, against the float
 * ulp of 2^-24) */
static inline void scdd__sincosf_tiny(float x, float *sn, float *cs)
{
    const float z = x * x;
    const float w = z * -1.66666666666666667e-01f + 0.0f; /* + 0: w = +0 at x = 0, so sin(-0) = -0 */
    *sn = x + x * w;
    *cs = 1.0f - 0.5f * z;
}

/* scdd_sincosf of an elastic joint's deflection (SCDD_SINCOS_TINY): the short series of
 * scdd__sincosf_tiny up to 2^-7 rad, scdd_sincosf_small beyond */
static inline void scdd_sincosf_tiny(float x, float *s, float *c)
{
    if (!(fabsf(x) <= SCDD_TINY_ANGLE_F)) {
        scdd_sincosf_small(x, s, c);
        return;
    }
    scdd__sincosf_tiny(x, s, c);
}

/* scdd_sincosf without its branches, for |x| <= SCDD_SINCOS_LANE_MAX only (the caller checks):
 * the same arithmetic, the quadrant applied by bit operations (see scdd_sincos_lane) */
static inline void scdd_sincosf_lane(float x, float *s, float *c)
{
    static const float PIO2_1 = 1.5707855225e+00f;  /* 0x3fc90f80 */
    static const float PIO2_2 = 1.0804273188e-05f;  /* 0x37354400 */
    static const float PIO2_2T = 6.0770999344e-11f; /* 0x2e85a308 */
    static const float INV_PIO2 = 6.3661977236e-01f;
    float fk, r, sn, cs;
    int k;
    uint32_t u, us, uc, m, u0, u1;
    k = (int)(x * INV_PIO2 + (x >= 0.0f ? 0.5f : -0.5f));
    fk = (float)k;
    r = (x - fk * PIO2_1) - fk * PIO2_2;
    r -= fk * PIO2_2T;
    scdd__sincosf_poly(r, &sn, &cs);
    u = (uint32_t)k;
    memcpy(&us, &sn, sizeof us);
    memcpy(&uc, &cs, sizeof uc);
    m = (uint32_t)0 - (u & 1u);
    u0 = ((us & ~m) | (uc & m)) ^ ((u & 2u) << 30);
    u1 = ((uc & ~m) | (us & m)) ^ (((u + 1u) & 2u) << 30);
    memcpy(s, &u0, sizeof u0);
    memcpy(c, &u1, sizeof u1);
}

/* scdd_sincosf_tiny without its branch (see scdd_sincos_tiny_lane) */
static inline void scdd_sincosf_tiny_lane(float x, float *s, float *c)
{
    float s1, c1, s2, c2;
    uint32_t m, a1, b1, a2, b2;
    scdd_sincosf_lane(x, &s1, &c1);
    scdd__sincosf_tiny(x, &s2, &c2);
    m = (uint32_t)0 - (uint32_t)(fabsf(x) <= SCDD_TINY_ANGLE_F);
    memcpy(&a1, &s1, sizeof a1);
    memcpy(&b1, &c1, sizeof b1);
    memcpy(&a2, &s2, sizeof a2);
    memcpy(&b2, &c2, sizeof b2);
    a1 = (a1 & ~m) | (a2 & m);
    b1 = (b1 & ~m) | (b2 & m);
    memcpy(s, &a1, sizeof a1);
    memcpy(c, &b1, sizeof b1);
}
#endif

#ifndef SCDD_USE_FLOAT
/* the sine and cosine of y0 + y1 on [-pi/4, pi/4] (fdlibm's __kernel_sin with its tail, FreeBSD's
 * __kernel_cos): scdd_sincos's polynomials */
static inline void scdd__sincos_poly(double y0, double y1, double *sn, double *cs)
{
    static const double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                        S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                        S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
    static const double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                        C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                        C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;
    double z, zz, v, rs, rc, t, w;
    z = y0 * y0;
    zz = z * z;
    v = z * y0;
    rs = S2 + z * (S3 + z * S4) + z * zz * (S5 + z * S6);
    *sn = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * S1);
    rc = z * (C1 + z * (C2 + z * C3)) + zz * zz * (C4 + z * (C5 + z * C6));
    t = 0.5 * z;
    w = 1.0 - t;
    *cs = w + (((1.0 - w) - t) + (z * rc - y0 * y1));
}

/* *s = sin(x), *c = cos(x) in double with one argument reduction, for |x| <= 8e5 without a
 * branch or a call (the kernels call it once per joint angle; libm's sincos costs about 120
 * instructions); beyond, and for NaN or infinity, libm's sin and cos.
 * Reduction: k = nearest integer to x 2/pi (round to nearest by adding and subtracting 1.5 2^52),
 * r = x - k pi/2 with pi/2 in three parts (fdlibm's e_rem_pio2.c, its second iteration, good to
 * about 118 bits: the first two parts have 33 significant bits, so k * part is exact for
 * |k| < 2^20), returned as a head y0 and a tail y1. Kernels on [-pi/4, pi/4]: fdlibm's
 * __kernel_sin and FreeBSD's __kernel_cos (each below 1 ulp), with the tail. */
static inline void scdd_sincos(double x, double *s, double *c)
{
    static const double INVPIO2 = 6.36619772367581382433e-01, SHIFT = 6755399441055744.0; /* 1.5 2^52 */
    static const double PIO2_1 = 1.57079632673412561417e+00, PIO2_2 = 6.07710050630396597660e-11,
                        PIO2_2T = 2.02226624879595063154e-21;
    double fn, r, t, w, y0, y1, sn, cs;
    int n;
    if (!(fabs(x) <= 8.0e5)) {
        *s = sin(x);
        *c = cos(x);
        return;
    }
    fn = (x * INVPIO2 + SHIFT) - SHIFT;
    n = (int)fn;
    t = x - fn * PIO2_1;
    w = fn * PIO2_2;
    r = t - w;
    w = fn * PIO2_2T - ((t - r) - w);
    y0 = r - w;
    y1 = (r - y0) - w;
    scdd__sincos_poly(y0, y1, &sn, &cs);
    switch (n & 3) {
    case 0:
        *s = sn;
        *c = cs;
        break;
    case 1:
        *s = cs;
        *c = -sn;
        break;
    case 2:
        *s = -sn;
        *c = -cs;
        break;
    default:
        *s = -cs;
        *c = sn;
        break;
    }
}

/* scdd_sincos of an angle that is small by design (the kernels use it for the deflection of an
 * elastic joint, SCDD_SINCOS_SMALL): below pi/4 the reduction gives k = 0, y0 = x and y1 = +0
 * exactly, so it is skipped; the same bits as scdd_sincos for every x */
SCDD_ALWAYS_INLINE void scdd_sincos_small(double x, double *s, double *c)
{
    if (!(fabs(x) <= 0.785398)) {
        scdd_sincos(x, s, c);
        return;
    }
    scdd__sincos_poly(x, 0.0, s, c);
}

/* the sine and cosine of a tiny angle, |x| <= SCDD_TINY_ANGLE: the Taylor series to x^7 and x^6 (the
 * first terms left out, x^9/9! and x^8/8!, are below 2^-70 relative to the result); written as
 * fdlibm writes its kernels, the leading term added last and 1 - x^2/2 with its rounding error
 * carried, so both stay within an ulp (test_sincos.py) at a third of the full polynomials' work */
static inline void scdd__sincos_tiny(double x, double *sn, double *cs)
{
    static const double S1 = -1.66666666666666666667e-01, S2 = 8.33333333333333333333e-03,
                        S3 = -1.98412698412698412698e-04;
    static const double C1 = 4.16666666666666666667e-02, C2 = -1.38888888888888888889e-03;
    double z, zz, hz, w;
    z = x * x;
    zz = z * z;
    /* x (1 + w), w = z S1 + z^2 (S2 + z S3): written so that w = +0 at x = 0 and sin(-0) = -0 */
    w = z * S1 + zz * (S2 + z * S3);
    *sn = x + x * w;
    hz = 0.5 * z;
    w = 1.0 - hz;
    *cs = w + (((1.0 - w) - hz) + zz * (C1 + z * C2));
}

/* scdd_sincos of an elastic joint's deflection, an angle that stays far below a degree by design
 * (SCDD_SINCOS_TINY): the short series of scdd__sincos_tiny up to 2^-7 rad (0.45 degrees),
 * scdd_sincos_small beyond (a wrong guess costs a compare) */
SCDD_ALWAYS_INLINE void scdd_sincos_tiny(double x, double *s, double *c)
{
    if (!(fabs(x) <= SCDD_TINY_ANGLE)) {
        scdd_sincos_small(x, s, c);
        return;
    }
    scdd__sincos_tiny(x, s, c);
}

/* scdd_sincos without its branches, for |x| <= SCDD_SINCOS_LANE_MAX only (the caller checks; the
 * structure-of-arrays blocks of forward_batch do, per block): the same arithmetic and so the same
 * bits, the quadrant taken from the low bits of the shifted value and applied by bit operations,
 * so that a loop of it vectorizes */
static inline void scdd_sincos_lane(double x, double *s, double *c)
{
    static const double INVPIO2 = 6.36619772367581382433e-01, SHIFT = 6755399441055744.0; /* 1.5 2^52 */
    static const double PIO2_1 = 1.57079632673412561417e+00, PIO2_2 = 6.07710050630396597660e-11,
                        PIO2_2T = 2.02226624879595063154e-21;
    double sh, fn, r, t, w, y0, y1, sn, cs;
    uint64_t n, us, uc, m, u0, u1;
    sh = x * INVPIO2 + SHIFT;
    fn = sh - SHIFT;
    memcpy(&n, &sh, sizeof n); /* the low bits of sh are those of the integer fn */
    t = x - fn * PIO2_1;
    w = fn * PIO2_2;
    r = t - w;
    w = fn * PIO2_2T - ((t - r) - w);
    y0 = r - w;
    y1 = (r - y0) - w;
    scdd__sincos_poly(y0, y1, &sn, &cs);
    /* odd quadrant: swap; sine negative in quadrants 2, 3, cosine in 1, 2 (the sign bit flipped,
     * as a negation does); bit operations, no branch even where the compiler does not vectorize */
    memcpy(&us, &sn, sizeof us);
    memcpy(&uc, &cs, sizeof uc);
    m = (uint64_t)0 - (n & 1u);
    u0 = ((us & ~m) | (uc & m)) ^ ((n & 2u) << 62);
    u1 = ((uc & ~m) | (us & m)) ^ (((n + 1u) & 2u) << 62);
    memcpy(s, &u0, sizeof u0);
    memcpy(c, &u1, sizeof u1);
}

/* scdd_sincos_tiny without its branch, for |x| <= SCDD_SINCOS_LANE_MAX: both results, the one
 * scdd_sincos_tiny returns chosen by a mask (the same bits, a loop of it vectorizes) */
static inline void scdd_sincos_tiny_lane(double x, double *s, double *c)
{
    double s1, c1, s2, c2;
    uint64_t m, a1, b1, a2, b2;
    scdd_sincos_lane(x, &s1, &c1);
    scdd__sincos_tiny(x, &s2, &c2);
    m = (uint64_t)0 - (uint64_t)(fabs(x) <= SCDD_TINY_ANGLE);
    memcpy(&a1, &s1, sizeof a1);
    memcpy(&b1, &c1, sizeof b1);
    memcpy(&a2, &s2, sizeof a2);
    memcpy(&b2, &c2, sizeof b2);
    a1 = (a1 & ~m) | (a2 & m);
    b1 = (b1 & ~m) | (b2 & m);
    memcpy(s, &a1, sizeof a1);
    memcpy(c, &b1, sizeof b1);
}
#endif

/* Cholesky A = L L^T of the n x n symmetric matrix A (lower triangle read); L lower, upper set 0.
 * Returns SCDD_ERR_NOT_POSITIVE_DEFINITE if a pivot is <= SCDD_SINGULAR_TOL * max diag. */
int scdd_chol(scdd_real *L, const scdd_real *A, int n);

/* Solve L L^T x = b in place for m right-hand sides stored as the columns of B (n x m). */
void scdd_chol_solve(const scdd_real *L, int n, scdd_real *B, int m);

/* LDL^T A = L D L^T (unit lower L, diagonal d), for SPD A without square roots. */
int scdd_ldlt(scdd_real *L, scdd_real *d, const scdd_real *A, int n);

/* Solve L D L^T x = b in place for m right-hand sides (columns of B, n x m). */
void scdd_ldlt_solve(const scdd_real *L, const scdd_real *d, int n, scdd_real *B, int m);

/* LU with partial pivoting of the n x n matrix A, in place. piv[k] is the row swapped with row k
 * at step k (LAPACK convention). Returns SCDD_ERR_SINGULAR if a pivot is
 * <= SCDD_SINGULAR_TOL * max abs(A). */
int scdd_lu(scdd_real *A, int *piv, int n);

/* Solve A x = b in place after scdd_lu, for m right-hand sides (columns of B, n x m). */
void scdd_lu_solve(const scdd_real *LU, const int *piv, int n, scdd_real *B, int m);

/* Solve A^T x = b in place after scdd_lu (one right-hand side). */
void scdd_lu_solve_transposed(const scdd_real *LU, const int *piv, int n, scdd_real *b);

/* y[n] += a * x[n] */
void scdd_axpy(scdd_real *y, scdd_real a, const scdd_real *x, int n);

/* Baumgarte closure target at acceleration level: gamma = -2 alpha edot - beta^2 e. */
void scdd_baumgarte_target(scdd_real *gamma, const scdd_real *e, const scdd_real *edot,
                           scdd_real alpha, scdd_real beta, int n);

/* Precision-aware defaults. A configuration stored in scdd_real has a closure error of at least
 * its round-off, about SCDD_EPS * L for a robot of reach L (coordinates rounded to SCDD_EPS
 * relative, lever arms up to L): 8e-8 m in float and 1.4e-16 m in double for L = 0.65 m.
 *
 * Closure solve: Newton stops at SCDD_NEWTON_TOL_ULPS * SCDD_EPS * L, or at the round-off floor,
 * where the error has stopped halving while the Newton step is round-off too (at most
 * SCDD_NEWTON_ACCEPT_ULPS * SCDD_EPS * max(1, |q|)), at up to SCDD_NEWTON_ACCEPT_ULPS * SCDD_EPS * L.
 * (Near a fold of the workspace the error stalls too, but with steps far above round-off: that
 * stays SCDD_ERR_CLOSURE.) */
#define SCDD_NEWTON_TOL_ULPS ((scdd_real)4.0)
#define SCDD_NEWTON_ACCEPT_ULPS ((scdd_real)16.0)

/* Default Baumgarte gains for a step h and a robot of reach L (m): a critically damped closure
 * error, alpha = beta = w, with
 *   w = min(SCDD_BAUMGARTE_WH / h, sqrt(SCDD_BAUMGARTE_ACC_TOL / (SCDD_EPS * L))).
 * The first bound decays the closure error by e in 1 / SCDD_BAUMGARTE_WH steps while w h stays
 * far inside the stability region of RK4 and semi-implicit Euler. The second keeps the
 * acceleration that the target -beta^2 e makes of the closure error's round-off (beta^2 SCDD_EPS L)
 * below SCDD_BAUMGARTE_ACC_TOL (m/s^2): in double it never binds (w <= 8e6 1/s at L = 0.65 m), in
 * float it caps w near 110 1/s, where the gains of the first bound (5000 1/s at h = 1e-5 s) would
 * turn 8e-8 m of round-off into 2 m/s^2 of spurious acceleration. h <= 0: both gains 0 (off). */
#define SCDD_BAUMGARTE_WH ((scdd_real)0.05)
#define SCDD_BAUMGARTE_ACC_TOL ((scdd_real)1e-3)
void scdd_baumgarte_default_gains(scdd_real h, scdd_real length, scdd_real *alpha, scdd_real *beta);

/* x[k] += dx[k] with compensated (Kahan) summation, k < n: c[k] carries the low-order part that
 * the addition lost, and is fed back at the next addition. Integrating q += h qd over many steps
 * in float loses the increments' low digits (h qd is near the resolution of q); with the
 * compensation the state is accurate to about two roundings, whatever the number of steps. */
void scdd_add_compensated(scdd_real *x, scdd_real *c, const scdd_real *dx, int n);

#ifdef __cplusplus
}
#endif
#endif
