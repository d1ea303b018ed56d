//! Runs the fused CPU kernels compiled for the widest vector unit the CPU has.
//!
//! A release build targets baseline x86-64 (SSE2, four floats per instruction); AVX2 does
//! eight and AVX-512 sixteen. The kernels' loops are written so that their results do not
//! depend on the width (element-wise work, and sums over a fixed number of partial sums), so
//! the same command gives the same numbers whichever path runs.

/// Defines `fn $name(args) -> R` that runs its body compiled with AVX-512 or AVX2 where the
/// CPU has it (checked at run time), else as built. The body is inlined into each variant,
/// so that its loops (and the `#[inline(always)]` helpers it calls) are vectorized for it.
macro_rules! on_widest_simd {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[inline(always)]
            fn body($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) -> $ret {
                    body($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) -> $ret {
                    body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the feature the variant is compiled for
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: as above
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

pub(crate) use on_widest_simd;
