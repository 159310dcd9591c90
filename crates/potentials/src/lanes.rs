//! Four f64 lanes for the pair loops: a kernel written once against
//! [`Lanes`] and compiled twice, as plain arrays for any CPU and as AVX2
//! vectors where the CPU has them.
//!
//! Every operation rounds each lane exactly as the scalar operation would
//! (IEEE-754 add, subtract, multiply, divide; no fused multiply-add), so the
//! two compilations give the same bits. The AVX2 form exists because the
//! compiler's own vectorization of the array form was poor: it mixed scalar,
//! two-lane and four-lane instructions and spilled to the stack (perf
//! annotate of the 38-atom Lennard-Jones loop).

use std::ops::{Add, Div, Mul, Sub};

/// Lanes handled side by side.
pub(crate) const LANES: usize = 4;

/// [`LANES`] f64 values with lane-by-lane arithmetic.
pub(crate) trait Lanes:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    /// Every lane `value`.
    fn splat(value: f64) -> Self;
    /// The lanes from `values`.
    fn load(values: &[f64; LANES]) -> Self;
    /// The lanes into `out`.
    fn store(self, out: &mut [f64; LANES]);
    /// This value in the lanes where `a < limit` (false for NaN), +0 in the others.
    fn keep_where_less(self, a: Self, limit: Self) -> Self;

    /// The lanes as an array.
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        let mut out = [0.0; LANES];
        self.store(&mut out);
        out
    }

    /// The sum of the lanes in a fixed tree (pairs, then pairs of pairs, …).
    #[inline(always)]
    fn sum(self) -> f64 {
        let v = self.to_array();
        (v[0] + v[1]) + (v[2] + v[3])
    }
}

/// The array form, for any CPU.
#[derive(Clone, Copy)]
pub(crate) struct Portable([f64; LANES]);

macro_rules! portable_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl $trait for Portable {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                Portable(std::array::from_fn(|l| self.0[l] $op other.0[l]))
            }
        }
    };
}
portable_op!(Add, add, +);
portable_op!(Sub, sub, -);
portable_op!(Mul, mul, *);
portable_op!(Div, div, /);

impl Lanes for Portable {
    #[inline(always)]
    fn splat(value: f64) -> Self {
        Portable([value; LANES])
    }
    #[inline(always)]
    fn load(values: &[f64; LANES]) -> Self {
        Portable(*values)
    }
    #[inline(always)]
    fn store(self, out: &mut [f64; LANES]) {
        *out = self.0;
    }
    #[inline(always)]
    fn keep_where_less(self, a: Self, limit: Self) -> Self {
        Portable(std::array::from_fn(|l| {
            if a.0[l] < limit.0[l] { self.0[l] } else { 0.0 }
        }))
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::Avx2;

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx2 {
    //! The AVX2 form. Its values are made only inside functions compiled
    //! with `#[target_feature(enable = "avx2")]`, which are called only after
    //! `is_x86_feature_detected!("avx2")`: that is what makes the intrinsic
    //! calls below sound (they need AVX, a part of AVX2).

    use std::arch::x86_64::{
        __m256d, _CMP_LT_OQ, _mm256_add_pd, _mm256_and_pd, _mm256_cmp_pd, _mm256_div_pd,
        _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_storeu_pd, _mm256_sub_pd,
    };
    use std::ops::{Add, Div, Mul, Sub};

    use super::{LANES, Lanes};

    /// Four lanes in one AVX register; only for code running on a CPU with AVX2.
    #[derive(Clone, Copy)]
    pub(crate) struct Avx2(__m256d);

    macro_rules! avx2_op {
        ($trait:ident, $method:ident, $intrinsic:ident) => {
            impl $trait for Avx2 {
                type Output = Self;
                #[inline(always)]
                fn $method(self, other: Self) -> Self {
                    // SAFETY: see the module comment (the CPU has AVX).
                    Avx2(unsafe { $intrinsic(self.0, other.0) })
                }
            }
        };
    }
    avx2_op!(Add, add, _mm256_add_pd);
    avx2_op!(Sub, sub, _mm256_sub_pd);
    avx2_op!(Mul, mul, _mm256_mul_pd);
    avx2_op!(Div, div, _mm256_div_pd);

    impl Lanes for Avx2 {
        #[inline(always)]
        fn splat(value: f64) -> Self {
            // SAFETY: see the module comment.
            Avx2(unsafe { _mm256_set1_pd(value) })
        }
        #[inline(always)]
        fn load(values: &[f64; LANES]) -> Self {
            // SAFETY: the CPU has AVX (module comment) and `values` is 4
            // readable f64s; the load has no alignment requirement.
            Avx2(unsafe { _mm256_loadu_pd(values.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, out: &mut [f64; LANES]) {
            // SAFETY: as `load`, with `out` 4 writable f64s.
            unsafe { _mm256_storeu_pd(out.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn keep_where_less(self, a: Self, limit: Self) -> Self {
            // SAFETY: see the module comment. The ordered, quiet comparison
            // is false for NaN, as `<` is; its all-zero lanes give +0.
            Avx2(unsafe { _mm256_and_pd(self.0, _mm256_cmp_pd::<_CMP_LT_OQ>(a.0, limit.0)) })
        }
    }
}
