//! [`F2`], two f64 lanes that move together: the number type of the lane kernels ([`crate::TwoStageKernels2`]), which step two
//! campaign runs per instruction.
//!
//! Every operation is the IEEE operation of each lane (add, subtract, multiply, divide, square root, negate, absolute value), so a
//! lane computes exactly the bits the same f64 code computes; the transcendental functions are applied lane by lane with the
//! function the caller passes ([`F2::map`]), so they too are the scalar code's. On x86_64 the lanes are an SSE2 register (part of
//! the architecture's baseline, so no feature detection), elsewhere an array that the compiler may or may not vectorise.

use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

#[cfg(target_arch = "x86_64")]
use core::arch::x86_64 as arch;

/// Two f64 lanes.
#[derive(Clone, Copy)]
#[repr(transparent)]
pub struct F2(
    #[cfg(target_arch = "x86_64")] arch::__m128d,
    #[cfg(not(target_arch = "x86_64"))] [f64; 2],
);

impl core::fmt::Debug for F2 {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_tuple("F2")
            .field(&self.lane(0))
            .field(&self.lane(1))
            .finish()
    }
}

impl PartialEq for F2 {
    fn eq(&self, o: &F2) -> bool {
        self.to_array() == o.to_array()
    }
}

impl Default for F2 {
    fn default() -> F2 {
        F2::ZERO
    }
}

/// Lane-wise comparison results, for [`F2::select`]: on x86_64 an SSE2 compare mask (all ones or all zeros per lane), so that a select
/// is three bitwise operations without a branch.
#[derive(Clone, Copy)]
#[repr(transparent)]
pub struct Mask2(
    #[cfg(target_arch = "x86_64")] arch::__m128d,
    #[cfg(not(target_arch = "x86_64"))] [bool; 2],
);

impl core::fmt::Debug for Mask2 {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_tuple("Mask2")
            .field(&self.lane(0))
            .field(&self.lane(1))
            .finish()
    }
}

impl Mask2 {
    /// Whether any lane is set.
    #[inline(always)]
    pub fn any(self) -> bool {
        self.bits() != 0
    }
    /// Lane `i`.
    #[inline(always)]
    pub fn lane(self, i: usize) -> bool {
        self.bits() >> i & 1 == 1
    }
    /// Bit i set where lane i is.
    #[inline(always)]
    fn bits(self) -> i32 {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: SSE2 is part of x86_64's baseline.
            unsafe { arch::_mm_movemask_pd(self.0) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            i32::from(self.0[0]) | i32::from(self.0[1]) << 1
        }
    }
}

#[cfg(target_arch = "x86_64")]
impl F2 {
    /// Both lanes 0.
    pub const ZERO: F2 = F2::from_array([0.0, 0.0]);

    /// Lanes `a` (0) and `b` (1).
    #[inline(always)]
    pub const fn new(a: f64, b: f64) -> F2 {
        F2::from_array([a, b])
    }
    /// The lanes as an array.
    #[inline(always)]
    pub const fn from_array(v: [f64; 2]) -> F2 {
        // SAFETY: __m128d and [f64; 2] have the same size and every bit pattern is valid for both.
        F2(unsafe { core::mem::transmute::<[f64; 2], arch::__m128d>(v) })
    }
    /// The lanes as an array.
    #[inline(always)]
    pub fn to_array(self) -> [f64; 2] {
        // SAFETY: as in `from_array`.
        unsafe { core::mem::transmute::<arch::__m128d, [f64; 2]>(self.0) }
    }
    /// Both lanes `v`.
    #[inline(always)]
    pub fn splat(v: f64) -> F2 {
        // SAFETY: SSE2 is part of x86_64's baseline.
        F2(unsafe { arch::_mm_set1_pd(v) })
    }
    /// The square root of each lane (IEEE, as f64::sqrt).
    #[inline(always)]
    pub fn sqrt(self) -> F2 {
        F2(unsafe { arch::_mm_sqrt_pd(self.0) })
    }
    /// |lane| (the sign bit cleared, as f64::abs).
    #[inline(always)]
    pub fn abs(self) -> F2 {
        let m = F2::splat(f64::from_bits(!(1u64 << 63)));
        F2(unsafe { arch::_mm_and_pd(self.0, m.0) })
    }
}

#[cfg(not(target_arch = "x86_64"))]
impl F2 {
    /// Both lanes 0.
    pub const ZERO: F2 = F2([0.0, 0.0]);

    /// Lanes `a` (0) and `b` (1).
    #[inline(always)]
    pub const fn new(a: f64, b: f64) -> F2 {
        F2([a, b])
    }
    /// The lanes as an array.
    #[inline(always)]
    pub const fn from_array(v: [f64; 2]) -> F2 {
        F2(v)
    }
    /// The lanes as an array.
    #[inline(always)]
    pub fn to_array(self) -> [f64; 2] {
        self.0
    }
    /// Both lanes `v`.
    #[inline(always)]
    pub fn splat(v: f64) -> F2 {
        F2([v, v])
    }
    /// The square root of each lane (IEEE, as f64::sqrt).
    #[inline(always)]
    pub fn sqrt(self) -> F2 {
        let [a, b] = self.0;
        F2([libm::sqrt(a), libm::sqrt(b)])
    }
    /// |lane| (the sign bit cleared, as f64::abs).
    #[inline(always)]
    pub fn abs(self) -> F2 {
        self.map(f64::abs)
    }
}

impl F2 {
    /// Lane `i` (0 or 1).
    #[inline(always)]
    pub fn lane(self, i: usize) -> f64 {
        self.to_array()[i]
    }
    /// `f` applied to each lane (the transcendental functions: the scalar code's own function, lane by lane).
    #[inline(always)]
    pub fn map(self, f: impl Fn(f64) -> f64) -> F2 {
        let [a, b] = self.to_array();
        F2::new(f(a), f(b))
    }
    /// `f` of each lane of `self` and `o`.
    #[inline(always)]
    pub fn zip_map(self, o: F2, f: impl Fn(f64, f64) -> f64) -> F2 {
        let ([a, b], [c, d]) = (self.to_array(), o.to_array());
        F2::new(f(a, c), f(b, d))
    }
    /// `f` of each lane, for a function with two results (sin_cos).
    #[inline(always)]
    pub fn map_pair(self, f: impl Fn(f64) -> (f64, f64)) -> (F2, F2) {
        let [a, b] = self.to_array();
        let ((s0, c0), (s1, c1)) = (f(a), f(b));
        (F2::new(s0, s1), F2::new(c0, c1))
    }
    /// Per lane, `self < o` (false where either is NaN, as f64's `<`).
    #[inline(always)]
    pub fn lt(self, o: F2) -> Mask2 {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: SSE2 is part of x86_64's baseline.
            Mask2(unsafe { arch::_mm_cmplt_pd(self.0, o.0) })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            Mask2([self.0[0] < o.0[0], self.0[1] < o.0[1]])
        }
    }
    /// Per lane, `self > o`.
    #[inline(always)]
    pub fn gt(self, o: F2) -> Mask2 {
        o.lt(self)
    }
    /// Per lane, `self >= o` (false where either is NaN, as f64's `>=`).
    #[inline(always)]
    pub fn ge(self, o: F2) -> Mask2 {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: SSE2 is part of x86_64's baseline.
            Mask2(unsafe { arch::_mm_cmple_pd(o.0, self.0) })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            Mask2([self.0[0] >= o.0[0], self.0[1] >= o.0[1]])
        }
    }
    /// Whether both lanes are finite (a solve refuses both lanes where either is not).
    #[inline(always)]
    pub fn is_finite(self) -> bool {
        let [a, b] = self.to_array();
        a.is_finite() & b.is_finite()
    }
    /// Per lane, `a` where `m` is set, else `b`.
    #[inline(always)]
    pub fn select(m: Mask2, a: F2, b: F2) -> F2 {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: SSE2 is part of x86_64's baseline.
            F2(unsafe {
                arch::_mm_or_pd(arch::_mm_and_pd(m.0, a.0), arch::_mm_andnot_pd(m.0, b.0))
            })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let ([a0, a1], [b0, b1]) = (a.0, b.0);
            F2([if m.0[0] { a0 } else { b0 }, if m.0[1] { a1 } else { b1 }])
        }
    }
}

impl From<f64> for F2 {
    #[inline(always)]
    fn from(v: f64) -> F2 {
        F2::splat(v)
    }
}

macro_rules! binop {
    ($tr:ident, $f:ident, $intr:ident, $op:tt) => {
        impl $tr for F2 {
            type Output = F2;
            #[inline(always)]
            fn $f(self, o: F2) -> F2 {
                #[cfg(target_arch = "x86_64")]
                {
                    // SAFETY: SSE2 is part of x86_64's baseline.
                    F2(unsafe { arch::$intr(self.0, o.0) })
                }
                #[cfg(not(target_arch = "x86_64"))]
                {
                    F2([self.0[0] $op o.0[0], self.0[1] $op o.0[1]])
                }
            }
        }
        impl $tr<f64> for F2 {
            type Output = F2;
            #[inline(always)]
            fn $f(self, o: f64) -> F2 {
                self $op F2::splat(o)
            }
        }
        impl $tr<F2> for f64 {
            type Output = F2;
            #[inline(always)]
            fn $f(self, o: F2) -> F2 {
                F2::splat(self) $op o
            }
        }
    };
}

binop!(Add, add, _mm_add_pd, +);
binop!(Sub, sub, _mm_sub_pd, -);
binop!(Mul, mul, _mm_mul_pd, *);
binop!(Div, div, _mm_div_pd, /);

impl Neg for F2 {
    type Output = F2;
    /// The sign bit flipped, as f64's negation.
    #[inline(always)]
    fn neg(self) -> F2 {
        #[cfg(target_arch = "x86_64")]
        {
            let m = F2::splat(-0.0);
            // SAFETY: SSE2 is part of x86_64's baseline.
            F2(unsafe { arch::_mm_xor_pd(self.0, m.0) })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            F2([-self.0[0], -self.0[1]])
        }
    }
}

impl AddAssign for F2 {
    #[inline(always)]
    fn add_assign(&mut self, o: F2) {
        *self = *self + o;
    }
}

impl core::ops::MulAssign for F2 {
    #[inline(always)]
    fn mul_assign(&mut self, o: F2) {
        *self = *self * o;
    }
}

impl SubAssign for F2 {
    #[inline(always)]
    fn sub_assign(&mut self, o: F2) {
        *self = *self - o;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_lane_is_the_f64_operation_bit_for_bit() {
        let xs = [1.5, -0.0, 3.0e-310, -7.25, 1e300, f64::INFINITY, 0.1];
        for &a in &xs {
            for &b in &xs {
                let (fa, fb) = (F2::new(a, b), F2::new(b, a));
                let bits = |v: F2| v.to_array().map(f64::to_bits);
                assert_eq!(bits(fa + fb), [(a + b).to_bits(), (b + a).to_bits()]);
                assert_eq!(bits(fa - fb), [(a - b).to_bits(), (b - a).to_bits()]);
                assert_eq!(bits(fa * fb), [(a * b).to_bits(), (b * a).to_bits()]);
                assert_eq!(bits(fa / fb), [(a / b).to_bits(), (b / a).to_bits()]);
                assert_eq!(bits(-fa), [(-a).to_bits(), (-b).to_bits()]);
                assert_eq!(bits(fa.abs()), [a.abs().to_bits(), b.abs().to_bits()]);
                assert_eq!(
                    bits(2.0 * fa - fb * 3.0),
                    [(2.0 * a - b * 3.0).to_bits(), (2.0 * b - a * 3.0).to_bits()]
                );
            }
            let s = F2::new(a.abs(), 2.0).sqrt();
            assert_eq!(s.lane(0).to_bits(), libm::sqrt(a.abs()).to_bits());
        }
    }

    #[test]
    fn comparisons_are_f64_comparisons_lane_by_lane_nan_included() {
        let xs = [1.0, -1.0, 0.0, -0.0, f64::NAN, f64::INFINITY];
        for &a in &xs {
            for &b in &xs {
                let (x, y) = (F2::new(a, b), F2::new(b, a));
                for (m, want) in [
                    (x.lt(y), [a < b, b < a]),
                    (x.gt(y), [a > b, b > a]),
                    (x.ge(y), [a >= b, b >= a]),
                ] {
                    assert_eq!([m.lane(0), m.lane(1)], want, "{a} {b}");
                    assert_eq!(m.any(), want[0] | want[1]);
                }
            }
        }
    }

    #[test]
    fn select_takes_each_lane_from_the_side_its_mask_names() {
        let (a, b) = (F2::new(1.0, 2.0), F2::new(3.0, 0.5));
        let m = a.lt(b);
        assert!(m.lane(0) && !m.lane(1) && m.any());
        assert_eq!(F2::select(m, a, b).to_array(), [1.0, 0.5]);
    }
}
