/* The lane sine and cosine of the C output (f64): a C99 copy of codegen/src/backend/rust/sincos_lanes.rs, the kernel the Rust output calls, with the
 * same reduction paths and the same operations in the same order, so that each lane gets the Rust kernel's bits. A function takes the sin
 * and cos of all its angles that are inputs in one call after its loads. fdlibm's polynomial kernels (__kernel_sin, __kernel_cos) on
 * independent lanes: no range reduction when every |x| <= pi/4; below 1024 fdlibm's first Cody-Waite round (pio2_1, pio2_1t, the
 * remainder's tail passed to the kernels); libm's sin and cos for all lanes when any |x| >= 1024, any lane is NaN or infinite, or more
 * than 16 bits of some lane's remainder cancel. Within 1 ulp of the platform's libm (codegen/tests/sincos_lanes_c.rs); sin(-0.0) is -0.0. */
#ifndef FEEDLIN_SINCOS_LANES
#define FEEDLIN_SINCOS_LANES
#if defined(__GNUC__)
#define FEEDLIN_COLD __attribute__((cold, noinline))
#else
#define FEEDLIN_COLD
#endif
/* Inlined into each caller (as the Rust kernel's #[inline(always)]), where the lane count is a constant and the loops unroll. */
#if defined(__GNUC__)
#define FEEDLIN_INLINE __inline__ __attribute__((always_inline))
#else
#define FEEDLIN_INLINE
#endif

typedef union {
    double d;
    uint64_t u;
} feedlin_bits_;

static FEEDLIN_INLINE uint64_t feedlin_to_bits_(double v) {
    feedlin_bits_ b;
    b.d = v;
    return b.u;
}

static FEEDLIN_INLINE double feedlin_from_bits_(uint64_t u) {
    feedlin_bits_ b;
    b.u = u;
    return b.d;
}

/* The cold path: libm's sine and cosine per lane (magnitudes of 1024 or more, NaN, infinities, remainders near a multiple of pi/2). */
FEEDLIN_COLD static void feedlin_sincos_cold_(int n, const double *x, double *s, double *c) {
    int i;
    for (i = 0; i < n; i++) {
        s[i] = sin(x[i]);
        c[i] = cos(x[i]);
    }
}

/* fdlibm's __kernel_sin and __kernel_cos at |y| <= pi/4 (with the remainder's tail where tail_used), then quadrant q's swap and signs,
 * branch-free. The sine takes y's sign, so that the sine of -0 is -0 as in libm (the kernel's sum gives +0 there). */
static FEEDLIN_INLINE void feedlin_sincos_kernel_(int tail_used, double x, double t, uint64_t q, double *so, double *co) {
    const double S1 = -0.16666666666666632, S2 = 0.00833333333332249, S3 = -0.0001984126982985795, S4 = 2.7557313707070068e-06,
                 S5 = -2.5050760253406863e-08, S6 = 1.58969099521155e-10;
    const double C1 = 0.0416666666666666, C2 = -0.001388888888887411, C3 = 2.480158728947673e-05, C4 = -2.7557314351390663e-07,
                 C5 = 2.087572321298175e-09, C6 = -1.1359647557788195e-11;
    const double z = x * x;
    const double w = z * z;
    const double r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    const double v = z * x;
    const double rc = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    const double hz = 0.5 * z;
    const double wc = 1.0 - hz;
    const uint64_t swap = (uint64_t)0 - (q & 1);
    double s, c;
    uint64_t sb, cb, a, b;
    if (tail_used) {
        s = x - ((z * (0.5 * t - v * r) - t) - v * S1);
        c = wc + (((1.0 - wc) - hz) + (z * rc - x * t));
    } else {
        s = x + v * (S1 + z * r);
        c = wc + (((1.0 - wc) - hz) + z * rc);
    }
    s = copysign(s, x);
    sb = feedlin_to_bits_(s);
    cb = feedlin_to_bits_(c);
    a = (sb & ~swap) | (cb & swap);
    b = (cb & ~swap) | (sb & swap);
    *so = feedlin_from_bits_(a ^ ((q & 2) << 62));
    *co = feedlin_from_bits_(b ^ (((q + 1) & 2) << 62));
}

/* Sine and cosine of n angles at once (n >= 1): s[i] = sin(x[i]), c[i] = cos(x[i]). Each lane's reduction feeds its kernel in the same
 * loop iteration, and a cancelled remainder in any lane redoes them all on the cold path afterwards: with the remainders, tails and
 * quadrants stored to arrays in one loop and read back in another (as the Rust kernel's arrays read), gcc -O3 vectorised the two loops
 * with mismatched store and load widths, and the tri-rotor's b_beta took 1.12x the Rust output's time (0.95x this way). */
static FEEDLIN_INLINE void feedlin_sincos_lanes(int n, const double *x, double *s, double *c) {
    const double PIO4 = 0.7853981633974483, INVPIO2 = 0.6366197723675814, PIO2_1 = 1.5707963267341256, PIO2_1T = 6.077100506506192e-11;
    /* 1.5 * 2^52: x * 2/pi + TOINT rounds to the nearest integer k, and the low bits of its representation are k's (the quadrant). */
    const double TOINT = 6755399441055744.0;
    int small = 1, medium = 1, cancelled = 0, i;
    for (i = 0; i < n; i++) {
        /* Comparisons, not fabs(): NaN fails both; `&`, not `&&`: one test per lane instead of a branch per comparison. */
        small &= (x[i] <= PIO4) & (x[i] >= -PIO4);
        medium &= (x[i] < 1024.0) & (x[i] > -1024.0);
    }
    if (small) {
        for (i = 0; i < n; i++) feedlin_sincos_kernel_(0, x[i], 0.0, 0, &s[i], &c[i]);
        return;
    }
    if (!medium) {
        feedlin_sincos_cold_(n, x, s, c);
        return;
    }
    for (i = 0; i < n; i++) {
        const double k = x[i] * INVPIO2 + TOINT;
        const double kn = k - TOINT;
        const double r = x[i] - kn * PIO2_1;
        const double w = kn * PIO2_1T;
        const double y0 = r - w;
        cancelled |= y0 * y0 * 4294967296.0 < x[i] * x[i];
        feedlin_sincos_kernel_(1, y0, (r - y0) - w, feedlin_to_bits_(k), &s[i], &c[i]);
    }
    if (cancelled) feedlin_sincos_cold_(n, x, s, c);
}
#endif
