//! LayerNorm and GroupNorm over rows, as burn computes them (biased variance, `epsilon` 1e-5
//! inside the square root, then `gamma` and `beta` per channel).

use super::kernels::{Isa, dispatch, math};

/// burn's default `epsilon` for both norms.
const EPSILON: f32 = 1e-5;

/// Per-channel scale and shift of a norm.
#[derive(Debug, Clone)]
pub struct Affine {
    /// `gamma [channels]`.
    pub gamma: Vec<f32>,
    /// `beta [channels]`.
    pub beta: Vec<f32>,
}

impl Affine {
    /// Normalises each group of `width` consecutive values of `x` in place and applies the
    /// per-channel affine of the row (`x [rows, gamma.len()]`).
    fn apply(&self, isa: Isa, x: &mut [f32], width: usize) {
        let (gamma, beta) = (&self.gamma[..], &self.beta[..]);
        #[cfg(target_arch = "x86_64")]
        let x = if isa != Isa::Portable && width == 8 && gamma.len().is_multiple_of(8) {
            // The kernel takes four groups at a time: as many whole rows as fill that (1 row of
            // 32 channels, 2 of 16, 4 of 8 or 24), the rest below.
            let channels = gamma.len();
            let rows_per_step = 32 / gcd(32, channels);
            let fast = x.len() / channels / rows_per_step * rows_per_step * channels;
            let (head, tail) = x.split_at_mut(fast);
            // SAFETY: `Isa::detect` chose AVX2 or AVX-512 only where the CPU has AVX2 and FMA.
            unsafe { x86::normalise_eights(gamma, beta, head) };
            tail
        } else {
            x
        };
        dispatch!(isa, (gamma: &[f32], beta: &[f32], x: &mut [f32], width: usize) {
            normalise(gamma, beta, x, width)
        })
    }
}

/// The greatest common divisor of `a` and `b`.
#[cfg(target_arch = "x86_64")]
fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// The body of [`Affine::apply`], compiled per instruction set: each group's mean and biased
/// variance, summed by [`math::sum_lanes`].
#[inline(always)]
fn normalise(gamma: &[f32], beta: &[f32], x: &mut [f32], width: usize) {
    let channels = gamma.len();
    for row in x.chunks_exact_mut(channels) {
        for ((group, gamma), beta) in
            row.chunks_exact_mut(width).zip(gamma.chunks_exact(width)).zip(beta.chunks_exact(width))
        {
            let n = width as f32;
            let mean = math::sum_lanes(group, group, |v, _| v) / n;
            let var = math::sum_lanes(group, group, |v, _| (v - mean) * (v - mean)) / n;
            let inv = 1.0 / (var + EPSILON).sqrt();
            for ((v, gm), bt) in group.iter_mut().zip(gamma).zip(beta) {
                *v = (*v - mean) * inv * gm + bt;
            }
        }
    }
}

/// The decoder's GroupNorm (groups of 8) on AVX2: four groups per step, one vector each, their
/// sums in one tree of horizontal adds and their square roots and divisions in one vector.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::EPSILON;
    use crate::engine::kernels::math::x86::{broadcast_lanes, load8, store8, sums};

    /// [`super::normalise`] for groups of 8, on rows of a multiple of 8 channels whose total
    /// length `x.len()` is a multiple of 32: the groups four at a time, across rows where a row
    /// holds fewer than four, each with its channels' scale and shift.
    ///
    /// # Safety
    /// Call only where the CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn normalise_eights(gamma: &[f32], beta: &[f32], x: &mut [f32]) {
        let eighth = _mm_set1_ps(0.125);
        let channels = gamma.len();
        debug_assert!(channels.is_multiple_of(8) && x.len().is_multiple_of(32));
        // `(a + b) % channels` for `a < channels` and `b <= 32`, without a division.
        let wrap = |mut v: usize| {
            while v >= channels {
                v -= channels;
            }
            v
        };
        // Where the step's first group starts in its row.
        let mut first = 0;
        for row in x.chunks_exact_mut(32) {
            let at: [usize; 4] = std::array::from_fn(|i| wrap(first + 8 * i));
            first = wrap(first + 32);
            let v: [__m256; 4] = std::array::from_fn(|i| load8(row, 8 * i));
            let mean = _mm_mul_ps(sums(v), eighth);
            let mean = broadcast_lanes(mean);
            let d: [__m256; 4] = std::array::from_fn(|i| _mm256_sub_ps(v[i], mean[i]));
            let var = _mm_mul_ps(sums(std::array::from_fn(|i| _mm256_mul_ps(d[i], d[i]))), eighth);
            let inv = _mm_div_ps(_mm_set1_ps(1.0), _mm_sqrt_ps(_mm_add_ps(var, _mm_set1_ps(EPSILON))));
            let inv = broadcast_lanes(inv);
            for i in 0..4 {
                let y = _mm256_fmadd_ps(_mm256_mul_ps(d[i], inv[i]), load8(gamma, at[i]), load8(beta, at[i]));
                store8(row, 8 * i, y);
            }
        }
    }
}

/// LayerNorm over the last dimension.
#[derive(Debug, Clone)]
pub struct LayerNorm(pub Affine);

impl LayerNorm {
    /// Normalises every row of `x [rows, d]` in place.
    pub fn forward(&self, isa: Isa, x: &mut [f32]) {
        self.0.apply(isa, x, self.0.gamma.len());
    }
}

/// GroupNorm of a `[rows, channels]` input: each row's channels in `groups` equal groups.
#[derive(Debug, Clone)]
pub struct GroupNorm {
    /// Scale and shift.
    pub affine: Affine,
    /// Groups.
    pub groups: usize,
}

impl GroupNorm {
    /// Normalises every row of `x [rows, channels]` in place.
    pub fn forward(&self, isa: Isa, x: &mut [f32]) {
        self.affine.apply(isa, x, self.affine.gamma.len() / self.groups);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Row (1, 2, 3, 4): LayerNorm mean 2.5, variance 1.25, so (x - 2.5) / sqrt(1.25 + 1e-5);
    /// GroupNorm with two groups normalises (1, 2) and (3, 4) alone: -1, 1, -1, 1 (to 1e-4).
    #[test]
    fn layer_and_group_norm_by_hand() {
        let affine = Affine { gamma: vec![1.0; 4], beta: vec![0.0; 4] };
        let mut x = [1.0, 2.0, 3.0, 4.0];
        LayerNorm(affine.clone()).forward(Isa::detect(), &mut x);
        let s = (1.25f32 + 1e-5).sqrt();
        for (got, want) in x.iter().zip([-1.5 / s, -0.5 / s, 0.5 / s, 1.5 / s]) {
            assert!((got - want).abs() < 1e-6);
        }
        let mut y = [1.0, 2.0, 3.0, 4.0];
        GroupNorm { affine, groups: 2 }.forward(Isa::Portable, &mut y);
        for (got, want) in y.iter().zip([-1.0, 1.0, -1.0, 1.0]) {
            assert!((got - want).abs() < 1e-4, "{y:?}");
        }
    }

    /// Every instruction set normalises as the portable path does, to rounding (the sums are
    /// taken in other orders): groups of 8 (the AVX2 kernel on 8 to 64 channels, with the rows
    /// past its last step of four groups on the portable code) and of 32.
    #[test]
    fn every_instruction_set_normalises_alike() {
        for (channels, groups) in [(32, 4), (64, 8), (32, 1), (48, 6), (16, 2), (8, 1), (24, 3)] {
            let values =
                |n: usize, k: usize| -> Vec<f32> { (0..n).map(|i| ((i * k % 211) as f32 - 105.0) / 37.0).collect() };
            let affine = Affine { gamma: values(channels, 31), beta: values(channels, 17) };
            let norm = GroupNorm { affine, groups };
            let x = values(9 * channels, 7919);
            let mut reference = x.clone();
            norm.forward(Isa::Portable, &mut reference);
            for isa in Isa::available() {
                let mut y = x.clone();
                norm.forward(isa, &mut y);
                for (a, b) in y.iter().zip(&reference) {
                    assert!((a - b).abs() <= 2e-6 * b.abs().max(1.0), "{isa:?}, {channels}/{groups}: {a} against {b}");
                }
            }
        }
    }
}
