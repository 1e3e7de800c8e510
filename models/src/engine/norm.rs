//! LayerNorm and GroupNorm over rows, as burn computes them (biased variance, `epsilon` 1e-5
//! inside the square root, then `gamma` and `beta` per channel).

use super::kernels::{Isa, dispatch};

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
        dispatch!(isa, (gamma: &[f32], beta: &[f32], x: &mut [f32], width: usize) {
            normalise(gamma, beta, x, width)
        })
    }
}

/// The body of [`Affine::apply`], compiled per instruction set; groups of 8 (the decoder's
/// GroupNorm) with a fixed width, so the compiler unrolls and vectorises them.
#[inline(always)]
fn normalise(gamma: &[f32], beta: &[f32], x: &mut [f32], width: usize) {
    if width == 8 {
        return normalise_fixed::<8>(gamma, beta, x);
    }
    let channels = gamma.len();
    for row in x.chunks_exact_mut(channels) {
        for (g, group) in row.chunks_exact_mut(width).enumerate() {
            let n = width as f32;
            let mean = group.iter().sum::<f32>() / n;
            let var = group.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
            let inv = 1.0 / (var + EPSILON).sqrt();
            let (gamma, beta) = (&gamma[g * width..(g + 1) * width], &beta[g * width..(g + 1) * width]);
            for ((v, gm), bt) in group.iter_mut().zip(gamma).zip(beta) {
                *v = (*v - mean) * inv * gm + bt;
            }
        }
    }
}

#[inline(always)]
fn normalise_fixed<const W: usize>(gamma: &[f32], beta: &[f32], x: &mut [f32]) {
    let channels = gamma.len();
    for row in x.chunks_exact_mut(channels) {
        for ((group, gamma), beta) in row.chunks_exact_mut(W).zip(gamma.chunks_exact(W)).zip(beta.chunks_exact(W)) {
            let group: &mut [f32; W] = group.try_into().expect("group width");
            let n = W as f32;
            let mean = group.iter().sum::<f32>() / n;
            let var = group.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
            let inv = 1.0 / (var + EPSILON).sqrt();
            for j in 0..W {
                group[j] = (group[j] - mean) * inv * gamma[j] + beta[j];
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
}
