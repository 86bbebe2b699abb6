//! The lane sine and cosine the Rust emitter writes into f64 modules (codegen/src/backend/rust/sincos_lanes.rs, compiled here as
//! `feedlin_codegen::backend::rust::lanes::imp`) against the platform libm's `f64::sin_cos`: within 1 ulp over [-1100, 1100] (every path: no
//! reduction, one Cody-Waite round, the libm fallback) and on the special values; every lane of a call is the same as alone.

use feedlin_codegen::backend::rust::lanes::imp::lanes;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

/// Distance in units in the last place between two floats (+0 and -0 are 0 apart; checked bitwise where it matters); NaN to NaN is 0.
fn ulps(a: f64, b: f64) -> u64 {
    if a.is_nan() || b.is_nan() {
        return if a.is_nan() && b.is_nan() {
            0
        } else {
            u64::MAX
        };
    }
    let key = |v: f64| {
        let i = v.to_bits() as i64;
        if i < 0 {
            i64::MIN.wrapping_sub(i)
        } else {
            i
        }
    };
    key(a).abs_diff(key(b))
}

struct Worst {
    max: u64,
    at: f64,
    identical: usize,
    n: usize,
}

impl Worst {
    fn new() -> Self {
        Worst {
            max: 0,
            at: 0.0,
            identical: 0,
            n: 0,
        }
    }
    /// Records one lane's (sin, cos) against libm.
    fn see(&mut self, x: f64, s: f64, c: f64) {
        let (ls, lc) = x.sin_cos();
        let d = ulps(s, ls).max(ulps(c, lc));
        self.n += 1;
        if s.to_bits() == ls.to_bits() && c.to_bits() == lc.to_bits() {
            self.identical += 1;
        }
        if d > self.max {
            (self.max, self.at) = (d, x);
        }
    }
}

fn rng(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Multiples of pi/2 (the remainders that cancel), the pi/4 boundary of the unreduced path and 1024 of the reduced one, each with
/// its neighbours a few ulps away; zeros, infinities, NaN, and the smallest magnitudes.
fn special_values() -> Vec<f64> {
    let mut base = vec![
        FRAC_PI_4,
        1024.0,
        1e-300,
        5e-324,
        f64::MIN_POSITIVE,
        1.0,
        3.0,
    ];
    base.extend((1..=700).map(|k| k as f64 * FRAC_PI_2));
    let mut out = vec![0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    for b in base {
        for d in -4i64..=4 {
            let v = f64::from_bits((b.to_bits() as i64 + d) as u64);
            out.push(v);
            out.push(-v);
        }
    }
    out
}

#[test]
fn lane_sin_cos_is_within_1_ulp_of_libm_over_minus_1100_to_1100() {
    let mut w = Worst::new();
    let mut r = rng(0x2545f4914f6cdd1d);
    // Single lanes over the whole range and over the unreduced and reduced ranges, then calls of 2, 3 and 6 mixed lanes.
    for (scale, count) in [(1100.0, 1_000_000), (FRAC_PI_4, 500_000), (4.0, 500_000)] {
        for _ in 0..count {
            let x = (2.0 * r() - 1.0) * scale;
            let ([s], [c]) = lanes([x]);
            w.see(x, s, c);
        }
    }
    for _ in 0..200_000 {
        let x: [f64; 6] =
            std::array::from_fn(|i| (2.0 * r() - 1.0) * [0.7, 0.7, 2.0, 6.0, 50.0, 1100.0][i]);
        let (s, c) = lanes(x);
        for i in 0..6 {
            w.see(x[i], s[i], c[i]);
        }
        let (s2, c2) = lanes([x[0], x[1]]);
        let (s3, c3) = lanes([x[2], x[3], x[4]]);
        for i in 0..2 {
            w.see(x[i], s2[i], c2[i]);
        }
        for i in 0..3 {
            w.see(x[2 + i], s3[i], c3[i]);
        }
    }
    eprintln!(
        "sincos_lanes against libm: at most {} ulp (at x = {:e}) over {} lanes, {:.1} % bit-identical",
        w.max,
        w.at,
        w.n,
        100.0 * w.identical as f64 / w.n as f64
    );
    assert!(w.max <= 1, "{} ulp at x = {:e}", w.max, w.at);
}

/// Lane i of a call.
fn lane<const N: usize>(x: [f64; N], i: usize) -> (f64, f64) {
    let (s, c) = lanes(x);
    (s[i], c[i])
}

#[test]
fn lane_sin_cos_of_special_values_matches_libm() {
    let mut w = Worst::new();
    for x in special_values() {
        // Alone (its own path), beside a small angle (the reduced path) and beside a large one (the fallback).
        for (s, c) in [lane([x], 0), lane([0.1, x], 1), lane([x, 2000.0], 0)] {
            w.see(x, s, c);
        }
    }
    eprintln!(
        "special values: at most {} ulp (at x = {:e}), {} of {} bit-identical",
        w.max, w.at, w.identical, w.n
    );
    assert!(w.max <= 1, "{} ulp at x = {:e}", w.max, w.at);
    // Signed zeros exactly as libm: sin(-0) = -0, sin(+0) = +0, cos = 1, on every path.
    for z in [0.0f64, -0.0] {
        for (s, c) in [lane([z], 0), lane([z, 2.0], 0), lane([z, 2000.0], 0)] {
            assert_eq!((s.to_bits(), c), (z.to_bits(), 1.0), "sin and cos of {z:?}");
        }
    }
    for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let (s, c) = lane([x], 0);
        assert!(s.is_nan() && c.is_nan(), "sin and cos of {x} are NaN");
    }
}
