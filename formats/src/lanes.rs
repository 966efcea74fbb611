//! Two-lane `f64` arithmetic for the lookups that read the views of this crate.
//!
//! Lookups such as the density map's 32-node serendipity evaluation are short chains of
//! arithmetic that apply the same scalar factors to two fields (Φ and ρB). [`F64x2`] keeps
//! both in one SSE2 register, which the compiler does not reliably do by itself: the
//! density-map lookup runs about 1.5× faster than with the fields in a pair of scalars.
//!
//! SSE2 is part of every x86-64 target, so no detection is needed, and each lane rounds
//! exactly as the scalar operation would: results are bit-identical to the portable form
//! that other targets compile.
//!
//! Besides the memory map, this is the one place where Seam needs `unsafe`: the intrinsics
//! are `#[target_feature]` functions, which Rust asks to call in `unsafe` even where the
//! build enables the feature.

/// Two `f64` lanes in one SSE2 register (x86-64; a plain pair elsewhere): two fields of a
/// lookup side by side, so that every operation of the lookup acts on both at once.
///
/// The compiler does not reliably pack such pairs itself. SSE2 is part of every x86-64
/// target, so the operations need no detection; each lane rounds exactly as the scalar
/// operation would.
///
/// ```
/// use seam_formats::lanes::F64x2;
/// let a = F64x2::new(1.0, 2.0);
/// let b = a.mul(F64x2::splat(3.0)).add(a).sub(F64x2::new(0.5, 0.5));
/// assert_eq!(b.to_array(), [3.5, 7.5]);
/// ```
#[derive(Clone, Copy, Debug)]
pub struct F64x2(Pair);

#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
type Pair = std::arch::x86_64::__m128d;
#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
type Pair = [f64; 2];

#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod pair {
    //! The SSE2 forms. Every block below calls one SSE2 intrinsic that reads and writes
    //! registers only; the module is compiled only where SSE2 is enabled for the whole build.
    use super::F64x2;
    use std::arch::x86_64 as arch;

    impl F64x2 {
        /// `[a, b]`.
        #[inline(always)]
        pub fn new(a: f64, b: f64) -> F64x2 {
            // SAFETY: SSE2 is enabled for this build (module cfg); register operands only.
            F64x2(unsafe { arch::_mm_set_pd(b, a) })
        }
        /// `[x, x]`.
        #[inline(always)]
        pub fn splat(x: f64) -> F64x2 {
            // SAFETY: as in `new`.
            F64x2(unsafe { arch::_mm_set1_pd(x) })
        }
        /// Lane-wise `self + o`.
        #[inline(always)]
        #[allow(clippy::should_implement_trait)]
        pub fn add(self, o: F64x2) -> F64x2 {
            // SAFETY: as in `new`.
            F64x2(unsafe { arch::_mm_add_pd(self.0, o.0) })
        }
        /// Lane-wise `self − o`.
        #[inline(always)]
        #[allow(clippy::should_implement_trait)]
        pub fn sub(self, o: F64x2) -> F64x2 {
            // SAFETY: as in `new`.
            F64x2(unsafe { arch::_mm_sub_pd(self.0, o.0) })
        }
        /// Lane-wise `self · o`.
        #[inline(always)]
        #[allow(clippy::should_implement_trait)]
        pub fn mul(self, o: F64x2) -> F64x2 {
            // SAFETY: as in `new`.
            F64x2(unsafe { arch::_mm_mul_pd(self.0, o.0) })
        }
        /// The first lane.
        #[inline(always)]
        pub fn first(self) -> f64 {
            // SAFETY: as in `new`.
            unsafe { arch::_mm_cvtsd_f64(self.0) }
        }
        /// The second lane.
        #[inline(always)]
        pub fn second(self) -> f64 {
            // SAFETY: as in `new`.
            let high = unsafe { arch::_mm_unpackhi_pd(self.0, self.0) };
            // SAFETY: as in `new`.
            unsafe { arch::_mm_cvtsd_f64(high) }
        }
    }
}

#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
mod pair {
    //! The portable forms.
    use super::F64x2;

    impl F64x2 {
        /// `[a, b]`.
        #[inline(always)]
        pub fn new(a: f64, b: f64) -> F64x2 {
            F64x2([a, b])
        }
        /// `[x, x]`.
        #[inline(always)]
        pub fn splat(x: f64) -> F64x2 {
            F64x2([x, x])
        }
        /// Lane-wise `self + o`.
        #[inline(always)]
        #[allow(clippy::should_implement_trait)]
        pub fn add(self, o: F64x2) -> F64x2 {
            F64x2([self.0[0] + o.0[0], self.0[1] + o.0[1]])
        }
        /// Lane-wise `self − o`.
        #[inline(always)]
        #[allow(clippy::should_implement_trait)]
        pub fn sub(self, o: F64x2) -> F64x2 {
            F64x2([self.0[0] - o.0[0], self.0[1] - o.0[1]])
        }
        /// Lane-wise `self · o`.
        #[inline(always)]
        #[allow(clippy::should_implement_trait)]
        pub fn mul(self, o: F64x2) -> F64x2 {
            F64x2([self.0[0] * o.0[0], self.0[1] * o.0[1]])
        }
        /// The first lane.
        #[inline(always)]
        pub fn first(self) -> f64 {
            self.0[0]
        }
        /// The second lane.
        #[inline(always)]
        pub fn second(self) -> f64 {
            self.0[1]
        }
    }
}

impl F64x2 {
    /// `[first, second]`.
    #[inline(always)]
    pub fn to_array(self) -> [f64; 2] {
        [self.first(), self.second()]
    }
}
