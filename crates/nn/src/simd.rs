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
            if !$crate::simd::baseline_only() {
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

/// Set by a test to run the baseline build of the kernels.
#[cfg(test)]
static BASELINE_ONLY: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether the kernels must run their baseline build (only ever in a test).
#[inline(always)]
pub(crate) fn baseline_only() -> bool {
    #[cfg(test)]
    return BASELINE_ONLY.load(std::sync::atomic::Ordering::Relaxed);
    #[cfg(not(test))]
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::*;

    /// Output and gradients of both fused kernels on fixed inputs, flattened.
    fn kernels_output() -> Vec<f32> {
        let device = Device::flex().autodiff();
        let wave = |len: usize, f: f32, dims: [usize; 3]| {
            let v: Vec<f32> = (0..len).map(|k| ((k as f32) * f).sin()).collect();
            Tensor::<1>::from_floats(v.as_slice(), &device).reshape(dims)
        };
        let (b, t, h) = (37, 9, 8);
        let xw = wave(b * t * 4 * h, 0.37, [b, t, 4 * h]).require_grad();
        let w_hh = wave(h * 4 * h, 0.11, [1, h, 4 * h])
            .reshape([h, 4 * h])
            .require_grad();
        let (n, a, i) = (300, 5, 6);
        let x = wave(n * a * i, 0.23, [n, a, i]).require_grad();
        let w = wave(n * a, 0.71, [1, n, a])
            .reshape([n, a])
            .abs()
            .require_grad();
        let weight = wave(i * h, 0.53, [1, i, h]).reshape([i, h]).require_grad();
        let bias = wave(h, 1.7, [1, 1, h]).reshape([h]).require_grad();
        let lstm = crate::fused_lstm::lstm_recurrence(xw.clone(), w_hh.clone());
        let pooled = crate::fused_pooling::relu_weighted_sum(
            x.clone(),
            w.clone(),
            weight.clone(),
            bias.clone(),
        );
        let grads = ((lstm.clone() * lstm.clone()).sum() + (pooled.clone() * pooled.clone()).sum())
            .backward();
        let flat = |t: Tensor<1>| t.into_data().try_into_vec::<f32>().unwrap();
        let mut out = flat(lstm.flatten(0, 2));
        out.extend(flat(pooled.flatten(0, 1)));
        out.extend(flat(xw.grad(&grads).unwrap().flatten(0, 2)));
        out.extend(flat(w_hh.grad(&grads).unwrap().flatten(0, 1)));
        out.extend(flat(x.grad(&grads).unwrap().flatten(0, 2)));
        out.extend(flat(w.grad(&grads).unwrap().flatten(0, 1)));
        out.extend(flat(weight.grad(&grads).unwrap().flatten(0, 1)));
        out.extend(flat(bias.grad(&grads).unwrap()));
        out
    }

    #[test]
    fn the_baseline_and_the_widest_build_give_the_same_numbers() {
        let widest = kernels_output();
        BASELINE_ONLY.store(true, std::sync::atomic::Ordering::Relaxed);
        let baseline = kernels_output();
        BASELINE_ONLY.store(false, std::sync::atomic::Ordering::Relaxed);
        assert_eq!(widest.len(), baseline.len());
        let differing = widest
            .iter()
            .zip(&baseline)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(
            differing,
            0,
            "{differing} of {} numbers differ",
            widest.len()
        );
    }
}
