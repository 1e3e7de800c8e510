//! f32 matrix products `y = x W + b`, blocked so that each output tile stays in registers while
//! the whole inner dimension streams past it.
//!
//! Tiles are 64, 32, 16 or 8 columns wide by 2 or 4 rows (4 rows of 64 with AVX-512's 32
//! registers): at least eight independent accumulators, enough to hide the multiply-add
//! latency, each weight vector loaded once for all rows of the tile.

use super::math::madd;
use super::{Isa, dispatch};

/// `out [rows, n] = x [rows, k] w [k, n] + bias [n]`, with `rows = out.len() / n` and `n =
/// w.len() / k`; without `bias` the product alone.
///
/// # Panics
/// If the lengths do not fit these shapes.
pub fn matmul(isa: Isa, x: &[f32], k: usize, w: &[f32], bias: Option<&[f32]>, out: &mut [f32]) {
    let n = w.len() / k.max(1);
    assert!(k > 0 && n > 0 && w.len() == k * n && out.len().is_multiple_of(n), "matmul shapes");
    assert!(x.len() == out.len() / n * k && bias.is_none_or(|b| b.len() == n), "matmul shapes");
    dispatch!(isa, (x: &[f32], k: usize, w: &[f32], bias: Option<&[f32]>, out: &mut [f32], n: usize) {
        let mut j = 0;
        while j < n {
            j += match n - j {
                64.. if WIDE => tile_columns::<FMA, 64, 4>(x, k, w, n, bias, out, j),
                64.. => tile_columns::<FMA, 64, 2>(x, k, w, n, bias, out, j),
                32.. => tile_columns::<FMA, 32, 4>(x, k, w, n, bias, out, j),
                16.. => tile_columns::<FMA, 16, 4>(x, k, w, n, bias, out, j),
                8.. => tile_columns::<FMA, 8, 4>(x, k, w, n, bias, out, j),
                _ => narrow_columns::<FMA>(x, k, w, n, bias, out, j),
            };
        }
    })
}

/// Columns `j0 .. j0 + NB` of every row, `R` rows at a time; returns `NB`.
#[inline(always)]
fn tile_columns<const FMA: bool, const NB: usize, const R: usize>(
    x: &[f32],
    k: usize,
    w: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    out: &mut [f32],
    j0: usize,
) -> usize {
    let rows = out.len() / n;
    let mut r = 0;
    while r + R <= rows {
        tile::<FMA, NB, R>(x, k, w, n, bias, out, r, j0);
        r += R;
    }
    while r < rows {
        tile::<FMA, NB, 1>(x, k, w, n, bias, out, r, j0);
        r += 1;
    }
    NB
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<const FMA: bool, const NB: usize, const R: usize>(
    x: &[f32],
    k: usize,
    w: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    out: &mut [f32],
    r0: usize,
    j0: usize,
) {
    let mut acc = [[0f32; NB]; R];
    if let Some(b) = bias {
        for a in &mut acc {
            a.copy_from_slice(&b[j0..j0 + NB]);
        }
    }
    let x: [&[f32]; R] = std::array::from_fn(|i| &x[(r0 + i) * k..(r0 + i + 1) * k]);
    for (kk, row) in w.chunks_exact(n).enumerate().take(k) {
        // Loaded once into registers for all R rows.
        let wr: [f32; NB] = row[j0..j0 + NB].try_into().expect("tile width");
        for i in 0..R {
            let xv = x[i][kk];
            for j in 0..NB {
                acc[i][j] = madd::<FMA>(acc[i][j], xv, wr[j]);
            }
        }
    }
    for (i, a) in acc.iter().enumerate() {
        out[(r0 + i) * n + j0..(r0 + i) * n + j0 + NB].copy_from_slice(a);
    }
}

/// The last fewer-than-8 columns from `j0`, one row at a time; returns how many.
#[inline(always)]
fn narrow_columns<const FMA: bool>(
    x: &[f32],
    k: usize,
    w: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    out: &mut [f32],
    j0: usize,
) -> usize {
    for (xr, o) in x.chunks_exact(k).zip(out.chunks_exact_mut(n)) {
        for j in j0..n {
            let mut acc = bias.map_or(0.0, |b| b[j]);
            for (kk, &xv) in xr.iter().enumerate() {
                acc = madd::<FMA>(acc, xv, w[kk * n + j]);
            }
            o[j] = acc;
        }
    }
    n - j0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A product of every tile width and a remainder row, against a plain triple loop, on every
    /// instruction set this CPU has.
    #[test]
    fn every_tile_width_and_instruction_set_gives_the_plain_product() {
        let (rows, k, n) = (7, 13, 64 + 32 + 16 + 8 + 5);
        let x: Vec<f32> = (0..rows * k).map(|i| ((i * 37 % 101) as f32 - 50.0) / 25.0).collect();
        let w: Vec<f32> = (0..k * n).map(|i| ((i * 53 % 97) as f32 - 48.0) / 40.0).collect();
        let b: Vec<f32> = (0..n).map(|j| j as f32 * 0.01).collect();
        let mut want = vec![0f32; rows * n];
        for r in 0..rows {
            for j in 0..n {
                want[r * n + j] = b[j] + (0..k).map(|kk| x[r * k + kk] * w[kk * n + j]).sum::<f32>();
            }
        }
        for isa in Isa::available() {
            let mut out = vec![0f32; rows * n];
            matmul(isa, &x, k, &w, Some(&b), &mut out);
            let worst = out.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            assert!(worst < 1e-4, "{isa:?}: {worst}");
        }
    }
}
