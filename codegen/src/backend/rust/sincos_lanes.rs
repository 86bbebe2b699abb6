// The lane sine and cosine the Rust emitter writes into every f64 module whose functions take sin and cos of inputs (issue 23), once per
// module and private. This file is the emitted text (codegen/src/backend/rust/lanes.rs parses it into tokens and adds the flavour's cold path,
// `sincos_cold`) and is also compiled into feedlin-codegen as `lanes::imp`, where codegen/tests/sincos_lanes.rs checks it against libm.
// Only core: no inherent float method that needs std (so that the --no-std output can carry it unchanged).

/// Sine and cosine of `N` angles at once, for the generated functions, which take all their angles' sin and cos in one call at the top.
/// fdlibm's polynomial kernels (`__kernel_sin`, `__kernel_cos`) run on independent lanes, so that LLVM packs them into SIMD pairs:
/// no range reduction when every |x| <= pi/4; below 1024 fdlibm's first Cody-Waite round (`pio2_1`, `pio2_1t`, the remainder's tail
/// passed to the kernels); libm ([`sincos_cold`]) for all lanes when any |x| >= 1024, any lane is NaN or infinite, or more than 16 bits
/// of some lane's remainder cancel (within about 2^-16 |x| of a multiple of pi/2, where fdlibm goes on to its second round).
/// Within 1 ulp of the platform's libm (codegen/tests/sincos_lanes.rs); `sin(-0.0)` is `-0.0`.
#[inline(always)]
#[allow(clippy::all, reason = "generated kernel")]
fn sincos_lanes<const N: usize>(x: [f64; N]) -> ([f64; N], [f64; N]) {
    const PIO4: f64 = 0.7853981633974483;
    const INVPIO2: f64 = 0.6366197723675814;
    const PIO2_1: f64 = 1.5707963267341256;
    const PIO2_1T: f64 = 6.077100506506192e-11;
    // 1.5 * 2^52: x * 2/pi + TOINT rounds to the nearest integer n, and the low bits of its representation are n's (the quadrant).
    const TOINT: f64 = 6755399441055744.0;
    let (mut small, mut medium) = (true, true);
    for v in x {
        // Comparisons, not abs(): NaN fails both, and no std float method is needed.
        small &= v <= PIO4 && v >= -PIO4;
        medium &= v < 1024.0 && v > -1024.0;
    }
    if small {
        return sincos_kernels::<N, false>(x, [0.0; N], [0; N]);
    }
    if !medium {
        return sincos_cold(x);
    }
    let (mut y, mut tail, mut q) = ([0.0; N], [0.0; N], [0u64; N]);
    let mut cancelled = false;
    for i in 0..N {
        let k = x[i] * INVPIO2 + TOINT;
        q[i] = k.to_bits();
        let n = k - TOINT;
        let r = x[i] - n * PIO2_1;
        let w = n * PIO2_1T;
        let y0 = r - w;
        y[i] = y0;
        tail[i] = (r - y0) - w;
        cancelled |= y0 * y0 * 4294967296.0 < x[i] * x[i];
    }
    if cancelled {
        return sincos_cold(x);
    }
    sincos_kernels::<N, true>(y, tail, q)
}

/// fdlibm's `__kernel_sin` and `__kernel_cos` at |y| <= pi/4 (with the remainder's tail where `TAIL`), then quadrant q's swap and signs,
/// branch-free per lane. The sine takes y's sign, so that the sine of -0 is -0 as in libm (the kernel's sum gives +0 there).
#[inline(always)]
#[allow(clippy::all, reason = "generated kernel")]
fn sincos_kernels<const N: usize, const TAIL: bool>(
    y: [f64; N],
    tail: [f64; N],
    q: [u64; N],
) -> ([f64; N], [f64; N]) {
    const S1: f64 = -0.16666666666666632;
    const S2: f64 = 0.00833333333332249;
    const S3: f64 = -0.0001984126982985795;
    const S4: f64 = 2.7557313707070068e-06;
    const S5: f64 = -2.5050760253406863e-08;
    const S6: f64 = 1.58969099521155e-10;
    const C1: f64 = 0.0416666666666666;
    const C2: f64 = -0.001388888888887411;
    const C3: f64 = 2.480158728947673e-05;
    const C4: f64 = -2.7557314351390663e-07;
    const C5: f64 = 2.087572321298175e-09;
    const C6: f64 = -1.1359647557788195e-11;
    const SIGN: u64 = 1 << 63;
    let (mut so, mut co) = ([0.0; N], [0.0; N]);
    for i in 0..N {
        let (x, t) = (y[i], tail[i]);
        let z = x * x;
        let w = z * z;
        let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
        let v = z * x;
        let s = if TAIL {
            x - ((z * (0.5 * t - v * r) - t) - v * S1)
        } else {
            x + v * (S1 + z * r)
        };
        let s = f64::from_bits((s.to_bits() & !SIGN) | (x.to_bits() & SIGN));
        let rc = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
        let hz = 0.5 * z;
        let wc = 1.0 - hz;
        let c = if TAIL {
            wc + (((1.0 - wc) - hz) + (z * rc - x * t))
        } else {
            wc + (((1.0 - wc) - hz) + z * rc)
        };
        let swap = (q[i] & 1).wrapping_neg();
        let (sb, cb) = (s.to_bits(), c.to_bits());
        let a = (sb & !swap) | (cb & swap);
        let b = (cb & !swap) | (sb & swap);
        so[i] = f64::from_bits(a ^ ((q[i] & 2) << 62));
        co[i] = f64::from_bits(b ^ ((q[i].wrapping_add(1) & 2) << 62));
    }
    (so, co)
}

/// The cold path of [`sincos_lanes`]: libm's sine and cosine per lane (magnitudes of 1024 or more, NaN, infinities, remainders near a
/// multiple of pi/2). In the --no-std output the call is the libm crate's `sincos`.
#[cold]
#[inline(never)]
#[allow(clippy::all, reason = "generated kernel")]
fn sincos_cold<const N: usize>(x: [f64; N]) -> ([f64; N], [f64; N]) {
    let (mut s, mut c) = ([0.0; N], [0.0; N]);
    for i in 0..N {
        (s[i], c[i]) = x[i].sin_cos();
    }
    (s, c)
}
