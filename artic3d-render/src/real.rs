//! The floating-point scalar the kernels are generic over (`f32` for speed, `f64` for
//! finite-difference gradient checks).

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A real scalar type the rasterizer kernels run on: implemented for `f32` and `f64`.
pub trait Real:
    Copy
    + Debug
    + Default
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + candle_core::WithDType
{
    /// Zero.
    const ZERO: Self;
    /// One.
    const ONE: Self;
    /// Converts from `f64` (rounding for `f32`).
    fn of(x: f64) -> Self;
    /// Converts to `f64`.
    fn f64(self) -> f64;
    /// `e^self`.
    fn exp(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// The larger of two values (NaN-free inputs assumed).
    #[inline]
    fn max_r(self, other: Self) -> Self {
        if self > other { self } else { other }
    }
    /// The smaller of two values (NaN-free inputs assumed).
    #[inline]
    fn min_r(self, other: Self) -> Self {
        if self < other { self } else { other }
    }
    /// Whether the value is finite.
    fn finite(self) -> bool;
    /// Largest integer not greater than the value.
    fn floor(self) -> Self;
    /// `floor(x)` as an `i32`, saturating at ±10⁹ (far outside any image); no libm call.
    fn floor_i32(self) -> i32;
    /// An integer key with the same order as the value, for non-negative values that are not
    /// NaN (+0.0 and positive numbers, +∞ included). Used to sort fragments by depth.
    fn order_key(self) -> u64;
    /// A fragment's (depth, face id) packed into one integer that orders like the pair
    /// (`u64` for `f32` depths, whose keys fit 32 bits; `u128` for `f64`).
    type Packed: FragmentKey;
}

/// A packed (depth key, face id): one integer compare instead of a tuple compare, and half
/// the memory for `f32`.
pub trait FragmentKey: Copy + Ord + Send + Sync + Debug + 'static {
    /// The key of a pixel a face does not reach: after every real depth, before
    /// [`FragmentKey::none_with`]`(id)` for every id > 0.
    const NONE: Self;
    /// Packs an order key (below the type's none-key) and a face id.
    fn pack(key: u64, id: u32) -> Self;
    /// The none-key a non-candidate carries (packed with its id).
    fn none_with(id: u32) -> Self;
    /// The face id.
    fn id(self) -> u32;
}

/// `FragmentKey` for `$t`, packing a depth key of `$depth`'s width above a 32-bit face id.
macro_rules! impl_fragment_key {
    ($t:ty, $depth:ty) => {
        impl FragmentKey for $t {
            const NONE: Self = (<$depth>::MAX as $t) << 32;
            #[inline]
            fn pack(key: u64, id: u32) -> Self {
                debug_assert!(key < <$depth>::MAX as u64);
                (<$t>::from(key) << 32) | <$t>::from(id)
            }
            #[inline]
            fn none_with(id: u32) -> Self {
                Self::NONE | <$t>::from(id)
            }
            #[inline]
            fn id(self) -> u32 {
                self as u32
            }
        }
    };
}
impl_fragment_key!(u64, u32);
impl_fragment_key!(u128, u64);

macro_rules! impl_real {
    ($t:ty, $packed:ty, $exp:path) => {
        impl Real for $t {
            type Packed = $packed;
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline]
            fn of(x: f64) -> Self {
                x as $t
            }
            #[inline]
            fn f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn exp(self) -> Self {
                $exp(self)
            }
            #[inline]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline]
            fn finite(self) -> bool {
                self.is_finite()
            }
            #[inline]
            fn floor(self) -> Self {
                <$t>::floor(self)
            }
            #[inline]
            fn floor_i32(self) -> i32 {
                // Exact: |x| ≤ 1e9 < 2³¹, and a float that large is an integer already.
                let x = self.max(-1e9).min(1e9);
                let i = x as i32;
                if (i as $t) > x { i - 1 } else { i }
            }
            #[inline]
            fn order_key(self) -> u64 {
                // IEEE-754 bit patterns of non-negative floats are ordered like the floats.
                u64::from(self.to_bits())
            }
        }
    };
}
impl_real!(f32, u64, exp_f32);
impl_real!(f64, u128, f64::exp);

/// `e^x` in `f32`, inline: within 2 ulp of the correctly rounded value for
/// −87.3 ≤ x ≤ 88; 0 below (where `f32::exp` returns subnormals under 1.2e-38) and `e^88`
/// (≈ 1.65e38, finite) above. NaN-free input assumed.
///
/// The shaders' occupancies and sigmoids call it for every fragment; `f32::exp` is an
/// out-of-line libm call, this is a short inline polynomial with no call. The `f64` kernels
/// (the finite-difference checks) keep `f64::exp`.
#[inline]
fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that n · LN2_HI is exact for |n| ≤ 128 (Cody–Waite).
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5 · 2²³: adding it rounds to an integer in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    if x < -87.336_55 {
        return 0.0;
    }
    let x = x.min(88.0);
    // n = round(x / ln 2), as a float and as an integer, without a float → int conversion.
    let shifted = x * LOG2E + ROUND;
    let n = shifted - ROUND;
    let n_int = shifted.to_bits() as i32 - ROUND.to_bits() as i32;
    // r in [−ln 2 / 2, ln 2 / 2]; e^r by its Taylor series to r⁷ (truncation < 4e-9).
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // 2ⁿ from its exponent bits (n ∈ [−126, 127] here).
    p * f32::from_bits(((n_int + 127) as u32) << 23)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative error against `f64::exp`, in units of `f32::EPSILON` (2⁻²³).
    fn ulps(x: f32) -> f64 {
        let exact = f64::from(x).exp();
        (f64::from(exp_f32(x)) - exact).abs() / exact / f64::from(f32::EPSILON)
    }

    #[test]
    fn exp_f32_is_within_two_ulp_over_its_range() {
        let worst = (0..=2_000_000)
            .map(|i| -87.3 + (88.0 + 87.3) * f64::from(i) / 2e6)
            .map(|x| ulps(x as f32))
            .fold(0.0, f64::max);
        assert!(worst <= 2.0, "worst error {worst:.2} ulp");
        // The occupancies' range, densely.
        let worst = (0..=1_000_000).map(|i| ulps(-10.0 * i as f32 / 1e6)).fold(0.0, f64::max);
        assert!(worst <= 2.0, "worst error on [-10, 0]: {worst:.2} ulp");
        assert_eq!(exp_f32(0.0), 1.0);
    }

    #[test]
    fn exp_f32_saturates_outside_its_range() {
        assert_eq!(exp_f32(-88.0), 0.0);
        assert_eq!(exp_f32(-1e30), 0.0);
        assert!(exp_f32(100.0).is_finite() && exp_f32(100.0) > 1e38);
        assert!(exp_f32(-87.3) > 0.0);
    }
}
