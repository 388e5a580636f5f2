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
    ($t:ty, $packed:ty) => {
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
                <$t>::exp(self)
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
impl_real!(f32, u64);
impl_real!(f64, u128);
