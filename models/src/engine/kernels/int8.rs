//! int8 matrix products: symmetric int8 weights per output channel, activations quantised per
//! row at run time, products accumulated in i32 and scaled back to f32.
//!
//! With `x ≈ s_x q_x` (one scale per row) and `W[:, n] ≈ s_n q_n` (one per column),
//! `y[n] = s_x s_n sum_k q_x[k] q_n[k] + b[n]`. The weights `q_n` are in `[-127, 127]`, the
//! activations `q_x` in `[-L, L]` with `L` the instruction set's [`activation_levels`], chosen so
//! that no instruction below can saturate; every path gives the integers of the portable path at
//! the same `L`:
//! - AVX-512 VNNI (`L = 127`): `vpdpbusd` multiplies unsigned by signed bytes, so the row is
//!   shifted to `q_x + 128` and `128 sum_k q_n[k]` is subtracted once per column;
//! - AVX2 (`L = 63`): `vpmaddubsw` multiplies unsigned by signed bytes too, so the row is shifted
//!   to `q_x + 64` (at most 127: its pairs are at most `2 * 127 * 127`, no i16 saturation),
//!   `vpmaddwd` with ones sums them into i32 and `64 sum_k q_n[k]` is subtracted once. Full
//!   8-bit rows would need the sign trick `vpmaddubsw(|q_x|, q_n sign(q_x))` instead, one more
//!   instruction per 32 multiply-accumulates: the 7-bit rows make the product about a sixth
//!   faster here, as PyTorch's `reduce_range` does on x86 for the same saturation;
//! - portable (`L = 127`): plain i32 loops.
//!
//! The sums are then scaled back in f32 (on AVX-512 with one fused multiply-add, so the last
//! bit of an output may differ between paths).
//!
//! Weights are packed `[ceil(k / 4), n16, 4]` (`n16` = `n` rounded up to 16, zero padded): four
//! consecutive `k` of one column are one 32-bit lane.

use super::math::round;
use super::{Isa, dispatch};

/// One layer's weights in int8, packed for the kernels.
#[derive(Debug, Clone)]
pub struct QuantWeights {
    /// Inner dimension.
    pub k: usize,
    /// Output columns.
    pub n: usize,
    /// Groups of four along `k`.
    k4: usize,
    /// `n` rounded up to a multiple of 16.
    n16: usize,
    /// `[k4, n16, 4]`.
    packed: Vec<i8>,
    /// Scale of each column, `[n16]` (0 in the padding).
    scales: Vec<f32>,
    /// `sum_k q[k, n]`, `[n16]`: times the row's shift, the correction the VNNI and AVX2 paths
    /// subtract for their unsigned rows.
    column_sums: Vec<i32>,
    /// The layer's bias, `[n16]` (zeros where it has none, and in the padding).
    bias: Vec<f32>,
}

/// The largest `|q_x|` of the activations `isa`'s product takes (see the module docs): 63 on
/// AVX2, whose unsigned-by-signed product saturates above `2 * 127 * 127`, else 127.
pub const fn activation_levels(isa: Isa) -> i32 {
    if matches!(isa, Isa::Avx2) { 63 } else { 127 }
}

/// What a row of [`activation_levels`] `levels` is shifted by to be unsigned: `levels + 1`.
#[cfg(target_arch = "x86_64")]
const fn shift_of(levels: i32) -> i32 {
    levels + 1
}

/// Rounds `x / scale` into `[-levels, levels]` (to nearest, ties to even).
#[inline(always)]
fn quantize(x: f32, inverse_scale: f32, levels: f32) -> i8 {
    round((x * inverse_scale).clamp(-levels, levels)).1 as i8
}

/// A row's scale `max / levels` and its inverse `levels / max` for the largest `|x|` of the row
/// (1 and 1 for a zero or non-finite maximum): two independent divisions, not one after the
/// other.
#[inline(always)]
fn scales_of(max: f32, levels: f32) -> (f32, f32) {
    if max > 0.0 && max.is_finite() { (max / levels, levels / max) } else { (1.0, 1.0) }
}

/// Zeroes the padding of a quantised row `qr` past its `k` values, when it has any (a `fill`
/// of nothing still called `memset` for every row: 1 % of an int8 pass).
#[inline(always)]
fn zero_padding(qr: &mut [i8], k: usize) {
    if k < qr.len() {
        qr[k..].fill(0);
    }
}

/// Rows the x86 quantisations take per batch (see `x86::batches`).
#[cfg(target_arch = "x86_64")]
const BATCH: usize = 64;

/// The largest `|x|`, in 16 lanes so that it vectorises.
#[inline(always)]
fn max_abs(x: &[f32]) -> f32 {
    let mut lanes = [0f32; 16];
    let chunks = x.chunks_exact(16);
    let rest = chunks.remainder();
    for chunk in chunks {
        for (l, v) in lanes.iter_mut().zip(chunk) {
            *l = l.max(v.abs());
        }
    }
    rest.iter().chain(&lanes).fold(0f32, |m, v| m.max(v.abs()))
}

impl QuantWeights {
    /// Quantises `w [k, n]` (row-major, `y = x w + bias`), each column with its own scale
    /// `max_k |w[k, n]| / 127`; the bias stays f32.
    pub fn new(w: &[f32], bias: Option<&[f32]>, k: usize, n: usize) -> QuantWeights {
        assert_eq!(w.len(), k * n, "weights shape");
        let (k4, n16) = (k.div_ceil(4), n.div_ceil(16) * 16);
        let mut scales = vec![0f32; n16];
        let mut packed = vec![0i8; k4 * n16 * 4];
        let mut column_sums = vec![0i32; n16];
        for j in 0..n {
            let max = (0..k).map(|kk| w[kk * n + j].abs()).fold(0f32, f32::max);
            let scale = if max > 0.0 { max / 127.0 } else { 1.0 };
            scales[j] = scale;
            for kk in 0..k {
                let q = quantize(w[kk * n + j], 1.0 / scale, 127.0);
                packed[((kk / 4) * n16 + j) * 4 + kk % 4] = q;
                column_sums[j] += i32::from(q);
            }
        }
        let mut padded_bias = vec![0f32; n16];
        if let Some(b) = bias {
            padded_bias[..n].copy_from_slice(b);
        }
        QuantWeights { k, n, k4, n16, packed, scales, column_sums, bias: padded_bias }
    }

    /// The padded row length of quantised activations: `k` rounded up to 4.
    pub fn row_len(&self) -> usize {
        self.k4 * 4
    }
}

/// Quantises `x [rows, k]` per row into `q [rows, k4 * 4]` (zero padded) and `scales [rows]`,
/// into `isa`'s [`activation_levels`].
pub fn quantize_rows(isa: Isa, x: &[f32], k: usize, q: &mut [i8], scales: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512Vnni {
        // SAFETY: `Isa::detect` chose this only where the CPU has the features.
        return unsafe { x86::quantize_rows_avx512(x, k, q, scales) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx2 {
        // SAFETY: as above.
        return unsafe { x86::quantize_rows_avx2(x, k, q, scales) };
    }
    quantize_rows_at(isa, activation_levels(isa), x, k, q, scales);
}

/// [`quantize_rows`] without architecture-specific code (compiled for `isa`), into
/// `[-levels, levels]`: the reference the x86 quantisations give bit for bit.
fn quantize_rows_at(isa: Isa, levels: i32, x: &[f32], k: usize, q: &mut [i8], scales: &mut [f32]) {
    let levels = levels as f32;
    dispatch!(isa, (levels: f32, x: &[f32], k: usize, q: &mut [i8], scales: &mut [f32]) {
        let padded = k.div_ceil(4) * 4;
        for ((row, qr), s) in x.chunks_exact(k).zip(q.chunks_exact_mut(padded)).zip(scales.iter_mut()) {
            let max = max_abs(row);
            let (scale, inverse) = scales_of(max, levels);
            for (qv, &v) in qr.iter_mut().zip(row) {
                *qv = quantize(v, inverse, levels);
            }
            zero_padding(qr, k);
            *s = scale;
        }
    })
}

/// `out [rows, n] = (q [rows, k4 * 4] · W) * scales_x * scales_w + bias`, from rows quantised
/// by [`quantize_rows`]. `acc` is scratch of at least `rows * n16` i32 for the portable path
/// (the AVX-512 VNNI and AVX2 kernels keep the sums in registers and scale them as they store).
///
/// # Panics
/// If the lengths do not fit.
pub fn matmul(isa: Isa, q: &[i8], row_scales: &[f32], w: &QuantWeights, out: &mut [f32], acc: &mut [i32]) {
    let (k4, n16, n) = (w.k4, w.n16, w.n);
    let rows = out.len() / n;
    assert!(q.len() >= rows * k4 * 4 && row_scales.len() >= rows, "int8 matmul shapes");
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512Vnni {
        // SAFETY: `Isa::detect` chose this only where the CPU has the features.
        return unsafe { x86::matmul_vnni(q, row_scales, w, out) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx2 {
        // SAFETY: as above.
        return unsafe { x86::matmul_avx2(q, row_scales, w, out) };
    }
    assert!(acc.len() >= rows * n16, "int8 matmul scratch");
    for r in 0..rows {
        row_portable(&q[r * k4 * 4..(r + 1) * k4 * 4], w, &mut acc[r * n16..(r + 1) * n16]);
    }
    let (scales, bias) = (&w.scales[..n], &w.bias[..n]);
    dispatch!(isa, (acc: &[i32], row_scales: &[f32], scales: &[f32], bias: &[f32], out: &mut [f32], n16: usize) {
        let n = scales.len();
        for ((o, a), &s) in out.chunks_exact_mut(n).zip(acc.chunks_exact(n16)).zip(row_scales) {
            for j in 0..n {
                o[j] = a[j] as f32 * (s * scales[j]) + bias[j];
            }
        }
    })
}

/// `n` rounded up to the 16 columns the packed weights and each row of `acc` hold.
pub fn padded_columns(n: usize) -> usize {
    n.div_ceil(16) * 16
}

fn row_portable(q: &[i8], w: &QuantWeights, acc: &mut [i32]) {
    acc.fill(0);
    for (g, x) in q.chunks_exact(4).enumerate() {
        let block = &w.packed[g * w.n16 * 4..(g + 1) * w.n16 * 4];
        for (a, wv) in acc.iter_mut().zip(block.chunks_exact(4)) {
            *a += (0..4).map(|j| i32::from(x[j]) * i32::from(wv[j])).sum::<i32>();
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{BATCH, QuantWeights};
    use crate::engine::kernels::math::x86::{load8, store8};

    /// The rows of `x [rows, k]` with their quantised rows (`padded` bytes each) and scales, in
    /// batches of [`BATCH`] rows: what the x86 quantisations take at a time.
    fn batches<'a>(
        x: &'a [f32],
        k: usize,
        q: &'a mut [i8],
        padded: usize,
        scales: &'a mut [f32],
    ) -> impl Iterator<Item = ((&'a [f32], &'a mut [i8]), &'a mut [f32])> {
        let rows = x.len() / k;
        x[..rows * k]
            .chunks(BATCH * k)
            .zip(q[..rows * padded].chunks_mut(BATCH * padded))
            .zip(scales[..rows].chunks_mut(BATCH))
    }

    /// [`super::quantize_rows`] on AVX-512: in batches of rows, three passes as on AVX2 (the
    /// maxima, then the scales of 16 rows at a time in two vector divisions, then the rows), so
    /// that no row waits behind the previous row's chain of maximum, division and conversion.
    /// Each row goes in 16-lane pieces, rounding to nearest even by the conversion itself and a
    /// saturating pack to bytes; only a row's last, partial piece is masked (a masked store is
    /// several times slower than a plain one on AMD's cores). The same numbers as the portable
    /// path.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    pub(super) fn quantize_rows_avx512(x: &[f32], k: usize, q: &mut [i8], scales: &mut [f32]) {
        const LEVELS: f32 = super::activation_levels(super::Isa::Avx512Vnni) as f32;
        let padded = k.div_ceil(4) * 4;
        let (whole, rest) = (k / 16, k % 16);
        let tail: __mmask16 = (1u16 << rest).wrapping_sub(1);
        let (low, high) = (_mm512_set1_ps(-LEVELS), _mm512_set1_ps(LEVELS));
        let mut inverses = [0f32; BATCH];
        for ((x, q), scales) in batches(x, k, q, padded, scales) {
            for (row, s) in x.chunks_exact(k).zip(scales.iter_mut()) {
                let mut max = _mm512_setzero_ps();
                for p in 0..whole {
                    // SAFETY: 16 of the row's readable f32.
                    let v = unsafe { _mm512_loadu_ps(row.as_ptr().add(16 * p)) };
                    max = _mm512_max_ps(max, _mm512_abs_ps(v));
                }
                if rest > 0 {
                    // SAFETY: the mask reads only the row's last `rest` values.
                    let v = unsafe { _mm512_maskz_loadu_ps(tail, row.as_ptr().add(16 * whole)) };
                    max = _mm512_max_ps(max, _mm512_abs_ps(v));
                }
                *s = _mm512_reduce_max_ps(max);
            }
            // `scales_of` on 16 rows at a time: `(max / L, L / max)`, or `(1, 1)` for a zero or
            // non-finite maximum (which fails both comparisons when it is NaN).
            let levels = _mm512_set1_ps(LEVELS);
            for (s, inverse) in scales.chunks_mut(16).zip(inverses.chunks_mut(16)) {
                let lanes: __mmask16 = (1u32 << s.len()).wrapping_sub(1) as u16;
                // SAFETY: the mask covers the `s.len()` readable and writable lanes of both.
                unsafe {
                    let max = _mm512_maskz_loadu_ps(lanes, s.as_ptr());
                    let usable = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(max, _mm512_setzero_ps())
                        & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(max, _mm512_set1_ps(f32::INFINITY));
                    let one = _mm512_set1_ps(1.0);
                    _mm512_mask_storeu_ps(s.as_mut_ptr(), lanes, _mm512_mask_div_ps(one, usable, max, levels));
                    _mm512_mask_storeu_ps(inverse.as_mut_ptr(), lanes, _mm512_mask_div_ps(one, usable, levels, max));
                }
            }
            for ((row, qr), &inverse) in x.chunks_exact(k).zip(q.chunks_exact_mut(padded)).zip(&inverses) {
                let inverse = _mm512_set1_ps(inverse);
                let bytes_of = |v: __m512| {
                    _mm512_cvtsepi32_epi8(_mm512_cvtps_epi32(_mm512_min_ps(
                        _mm512_max_ps(_mm512_mul_ps(v, inverse), low),
                        high,
                    )))
                };
                for p in 0..whole {
                    // SAFETY: 16 of the row's readable f32, and 16 of its writable bytes.
                    unsafe {
                        let bytes = bytes_of(_mm512_loadu_ps(row.as_ptr().add(16 * p)));
                        _mm_storeu_si128(qr.as_mut_ptr().add(16 * p).cast(), bytes);
                    }
                }
                if rest > 0 {
                    // SAFETY: the mask reads the row's last `rest` values and writes as many bytes.
                    unsafe {
                        let bytes = bytes_of(_mm512_maskz_loadu_ps(tail, row.as_ptr().add(16 * whole)));
                        _mm_mask_storeu_epi8(qr.as_mut_ptr().add(16 * whole), tail, bytes);
                    }
                }
                super::zero_padding(qr, k);
            }
        }
    }

    /// [`super::quantize_rows`] on AVX2: each row 32 values at a time, then in 8-lane pieces (the
    /// last `k % 8` values one by one, as the portable path does them), rounding to nearest even
    /// by the conversion itself and saturating packs to bytes. The same numbers as the portable
    /// path.
    #[target_feature(enable = "avx2")]
    pub(super) fn quantize_rows_avx2(x: &[f32], k: usize, q: &mut [i8], scales: &mut [f32]) {
        const LEVELS: f32 = super::activation_levels(super::Isa::Avx2) as f32;
        let padded = k.div_ceil(4) * 4;
        let whole = k / 8 * 8;
        let magnitude = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
        let (low, high) = (_mm256_set1_ps(-LEVELS), _mm256_set1_ps(LEVELS));
        // 32 at a time: two rounds of packs, then the 4-byte groups back in order.
        let order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
        let whole32 = k / 32 * 32;
        // In batches of rows, three passes: the maxima, their scales and inverses (divisions
        // side by side), the rows. One pass per row made each row one long chain of dependent
        // steps (maximum, division, conversion) that the next row waited behind.
        let mut inverses = [0f32; BATCH];
        for ((x, q), scales) in batches(x, k, q, padded, scales) {
            for (row, s) in x.chunks_exact(k).zip(scales.iter_mut()) {
                let mut max = _mm256_setzero_ps();
                for piece in row[..whole].chunks_exact(8) {
                    // SAFETY: 8 readable f32.
                    let v = unsafe { _mm256_loadu_ps(piece.as_ptr()) };
                    max = _mm256_max_ps(max, _mm256_and_ps(v, magnitude));
                }
                // The lanes' maximum by halving: 8 -> 4 -> 2 -> 1.
                let four = _mm_max_ps(_mm256_castps256_ps128(max), _mm256_extractf128_ps::<1>(max));
                let two = _mm_max_ps(four, _mm_movehl_ps(four, four));
                let one = _mm_max_ss(two, _mm_shuffle_ps::<1>(two, two));
                *s = row[whole..].iter().fold(_mm_cvtss_f32(one), |m, v| m.max(v.abs()));
            }
            for (s, inverse) in scales.iter_mut().zip(inverses.iter_mut()) {
                (*s, *inverse) = super::scales_of(*s, LEVELS);
            }
            for ((row, qr), &inverse) in x.chunks_exact(k).zip(q.chunks_exact_mut(padded)).zip(&inverses) {
                let wide = _mm256_set1_ps(inverse);
                let quantized = |piece: &[f32], at: usize| -> __m256i {
                    let v = load8(piece, at);
                    _mm256_cvtps_epi32(_mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(v, wide), low), high))
                };
                for (piece, out) in row[..whole32].chunks_exact(32).zip(qr.chunks_exact_mut(32)) {
                    let i: [__m256i; 4] = std::array::from_fn(|j| quantized(piece, 8 * j));
                    let bytes = _mm256_packs_epi16(_mm256_packs_epi32(i[0], i[1]), _mm256_packs_epi32(i[2], i[3]));
                    let out: &mut [i8; 32] = out.try_into().expect("32 bytes");
                    // SAFETY: 32 writable bytes.
                    unsafe { _mm256_storeu_si256(out.as_mut_ptr().cast(), _mm256_permutevar8x32_epi32(bytes, order)) };
                }
                for (piece, out) in row[whole32..whole].chunks_exact(8).zip(qr[whole32..].chunks_exact_mut(8)) {
                    let ints = quantized(piece, 0);
                    let words = _mm_packs_epi32(_mm256_castsi256_si128(ints), _mm256_extracti128_si256::<1>(ints));
                    let bytes = _mm_packs_epi16(words, words);
                    let out: &mut [i8; 8] = out.try_into().expect("8 bytes");
                    // SAFETY: 8 writable bytes.
                    unsafe { _mm_storel_epi64(out.as_mut_ptr().cast(), bytes) };
                }
                for (qv, &v) in qr[whole..k].iter_mut().zip(&row[whole..]) {
                    *qv = super::quantize(v, inverse, LEVELS);
                }
                super::zero_padding(qr, k);
            }
        }
    }

    /// The whole product on AVX-512 VNNI: a few rows at a time against up to 128 columns (up to
    /// 16 accumulators), each weight vector loaded once for all the rows, and the sums scaled,
    /// biased and stored straight from the registers (masked only at the last, partial block).
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
    pub(super) fn matmul_vnni(q: &[i8], row_scales: &[f32], w: &QuantWeights, out: &mut [f32]) {
        let rows = out.len() / w.n;
        // What `tile` reads and writes within, by pointer.
        assert!(
            out.len() == rows * w.n && q.len() >= rows * w.k4 * 4 && row_scales.len() >= rows,
            "int8 matmul shapes"
        );
        assert!(
            w.packed.len() == w.k4 * w.n16 * 4 && [w.scales.len(), w.column_sums.len(), w.bias.len()] == [w.n16; 3],
            "int8 packed weights"
        );
        let blocks = w.n16 / 16;
        // Rows per tile: four where the columns are one or two blocks, else two (against up to
        // 8 blocks), so that each weight vector loaded serves several rows.
        let rows_per_tile = if blocks <= 2 { 4 } else { 2 };
        let mut r = 0;
        while r < rows {
            let take = (rows - r).min(rows_per_tile);
            let mut b = 0;
            while b < blocks {
                // 8, 4, 2 or 1 blocks at a time: the largest that fits in what is left.
                let step = match blocks - b {
                    8.. => 8,
                    4..=7 => 4,
                    2..=3 => 2,
                    _ => 1,
                };
                // SAFETY (each): rows `r .. r + R` and blocks `b .. b + NB` are in bounds.
                unsafe {
                    match (take, step) {
                        (4, 2) => tile::<4, 2>(q, row_scales, w, out, r, b),
                        (4, 1) => tile::<4, 1>(q, row_scales, w, out, r, b),
                        (3, 2) => tile::<3, 2>(q, row_scales, w, out, r, b),
                        (3, 1) => tile::<3, 1>(q, row_scales, w, out, r, b),
                        (2, 8) => tile::<2, 8>(q, row_scales, w, out, r, b),
                        (2, 4) => tile::<2, 4>(q, row_scales, w, out, r, b),
                        (2, 2) => tile::<2, 2>(q, row_scales, w, out, r, b),
                        (2, 1) => tile::<2, 1>(q, row_scales, w, out, r, b),
                        (1, 8) => tile::<1, 8>(q, row_scales, w, out, r, b),
                        (1, 4) => tile::<1, 4>(q, row_scales, w, out, r, b),
                        (1, 2) => tile::<1, 2>(q, row_scales, w, out, r, b),
                        (1, 1) => tile::<1, 1>(q, row_scales, w, out, r, b),
                        _ => unreachable!("no {take} x {step} tile: more than 2 rows only against 1 or 2 blocks"),
                    }
                }
                b += step;
            }
            r += take;
        }
    }

    /// Rows `r0 .. r0 + R`, 16-column blocks `b0 .. b0 + NB`. Plain loops and pointers: a
    /// closure (`array::from_fn`) here was not inlined into this function, whose target
    /// features differ, and the calls and bounds checks cost more than the products.
    ///
    /// # Safety
    /// The CPU has AVX-512 VNNI; rows `r0 + R <= out.len() / w.n` (which `q` and `row_scales`
    /// hold, as [`matmul_vnni`] checks) and blocks `b0 + NB <= w.n16 / 16`.
    // The block index addresses the weights, the sums and the outputs alike.
    #[allow(clippy::needless_range_loop)]
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
    unsafe fn tile<const R: usize, const NB: usize>(
        q: &[i8],
        row_scales: &[f32],
        w: &QuantWeights,
        out: &mut [f32],
        r0: usize,
        b0: usize,
    ) {
        let (row_len, n16, n) = (w.k4 * 4, w.n16, w.n);
        const SHIFT: i32 = super::shift_of(super::activation_levels(super::Isa::Avx512Vnni));
        const { assert!(SHIFT.count_ones() == 1, "the shift is a power of two") };
        // `q_x + 128` is `q_x` with its top bit flipped.
        let flip = _mm512_set1_epi8(SHIFT as u8 as i8);
        let mut sum = [[_mm512_setzero_si512(); NB]; R];
        let mut x = [_mm512_setzero_si512(); R];
        // SAFETY: within the bounds the caller guarantees.
        unsafe {
            // The sums start at minus what the rows' shift adds, `-128 sum_k q_n[k]`, so that
            // the stores need no correction (the same integers: i32 sums wrap alike in any order).
            for bb in 0..NB {
                let sums = _mm512_loadu_si512(w.column_sums.as_ptr().add((b0 + bb) * 16).cast());
                let start =
                    _mm512_sub_epi32(_mm512_setzero_si512(), _mm512_slli_epi32::<{ SHIFT.trailing_zeros() }>(sums));
                for i in 0..R {
                    sum[i][bb] = start;
                }
            }
            let (rows, packed) = (q.as_ptr().add(r0 * row_len), w.packed.as_ptr().add(b0 * 64));
            for g in 0..w.k4 {
                for i in 0..R {
                    let word = rows.add(i * row_len + g * 4).cast::<i32>().read_unaligned();
                    x[i] = _mm512_xor_si512(_mm512_set1_epi32(word), flip);
                }
                for bb in 0..NB {
                    let wv = _mm512_loadu_si512(packed.add((g * n16 + bb * 16) * 4).cast());
                    for i in 0..R {
                        sum[i][bb] = _mm512_dpbusd_epi32(sum[i][bb], x[i], wv);
                    }
                }
            }
            let out = out.as_mut_ptr().add(r0 * n);
            for bb in 0..NB {
                let col = (b0 + bb) * 16;
                let scale = _mm512_loadu_ps(w.scales.as_ptr().add(col));
                let bias = _mm512_loadu_ps(w.bias.as_ptr().add(col));
                for i in 0..R {
                    let total = _mm512_cvtepi32_ps(sum[i][bb]);
                    let y = _mm512_fmadd_ps(total, _mm512_mul_ps(_mm512_set1_ps(row_scales[r0 + i]), scale), bias);
                    let o = out.add(i * n + col);
                    // A masked store only at the edge: on AMD's cores it is several times
                    // slower than a plain one.
                    if col + 16 <= n {
                        _mm512_storeu_ps(o, y);
                    } else {
                        _mm512_mask_storeu_ps(o, (1u16 << (n - col)) - 1, y);
                    }
                }
            }
        }
    }

    /// The whole product on AVX2: each row against up to 32 columns at a time (four 8-lane
    /// sums in registers), then corrected for the shift, scaled, biased and stored, rounding as
    /// the portable path does. Each group of four `q_x` is broadcast and shifted to `q_x + 64`
    /// once, and multiplied with each weight vector as unsigned bytes.
    #[target_feature(enable = "avx2")]
    pub(super) fn matmul_avx2(q: &[i8], row_scales: &[f32], w: &QuantWeights, out: &mut [f32]) {
        // Blocks past the last column (the padding to 16) are not computed.
        let (row_len, blocks, n) = (w.k4 * 4, w.n.div_ceil(8), w.n);
        let rows = out.len() / n;
        for r in 0..rows {
            let (qr, row) = (&q[r * row_len..(r + 1) * row_len], &mut out[r * n..(r + 1) * n]);
            let scale = row_scales[r];
            let mut b = 0;
            while b < blocks {
                match blocks - b {
                    4.. => block::<4>(qr, scale, w, row, b),
                    3 => block::<3>(qr, scale, w, row, b),
                    2 => block::<2>(qr, scale, w, row, b),
                    _ => block::<1>(qr, scale, w, row, b),
                }
                b += (blocks - b).min(4);
            }
        }
    }

    /// One row's 8-column blocks `b0 .. b0 + NB`.
    // The block index addresses the weights, the sums and the outputs alike.
    #[allow(clippy::needless_range_loop)]
    #[inline]
    #[target_feature(enable = "avx2")]
    fn block<const NB: usize>(qr: &[i8], row_scale: f32, w: &QuantWeights, row: &mut [f32], b0: usize) {
        let (n16, n) = (w.n16, w.n);
        const SHIFT: i32 = super::shift_of(super::activation_levels(super::Isa::Avx2));
        const { assert!(SHIFT.count_ones() == 1, "the shift is a power of two") };
        let ones = _mm256_set1_epi16(1);
        let shift = _mm256_set1_epi8(SHIFT as i8);
        // The sums start at minus what the row's shift adds, `-64 sum_k q_n[k]` (as in the VNNI
        // tiles: the same integers, and no correction at the stores). A plain loop: a closure
        // would not be inlined into this function, whose target features differ.
        let mut sum = [_mm256_setzero_si256(); NB];
        for bb in 0..NB {
            let sums: &[i32; 8] = w.column_sums[(b0 + bb) * 8..(b0 + bb + 1) * 8].try_into().expect("8 lanes");
            // SAFETY: 8 readable i32.
            let sums = unsafe { _mm256_loadu_si256(sums.as_ptr().cast()) };
            sum[bb] =
                _mm256_sub_epi32(_mm256_setzero_si256(), _mm256_slli_epi32::<{ SHIFT.trailing_zeros() as i32 }>(sums));
        }
        for (g, x) in qr.chunks_exact(4).enumerate().take(w.k4) {
            let x = _mm256_set1_epi32(i32::from_le_bytes([x[0] as u8, x[1] as u8, x[2] as u8, x[3] as u8]));
            // `q_x + 64` in [1, 127].
            let unsigned = _mm256_add_epi8(x, shift);
            let group = &w.packed[(g * n16 + b0 * 8) * 4..(g * n16 + (b0 + NB) * 8) * 4];
            for bb in 0..NB {
                let wv: &[i8; 32] = group[bb * 32..(bb + 1) * 32].try_into().expect("32 bytes");
                // SAFETY: `wv` is 32 readable bytes; unaligned loads are allowed.
                let wv = unsafe { _mm256_loadu_si256(wv.as_ptr().cast()) };
                let pairs = _mm256_maddubs_epi16(unsigned, wv);
                sum[bb] = _mm256_add_epi32(sum[bb], _mm256_madd_epi16(pairs, ones));
            }
        }
        let row_scale = _mm256_set1_ps(row_scale);
        for bb in 0..NB {
            let col = (b0 + bb) * 8;
            let (scale, bias) = (load8(&w.scales, col), load8(&w.bias, col));
            let total = sum[bb];
            // `a * (s_x * s_n) + b`, unfused, as the portable path computes it.
            let y = _mm256_add_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(total), _mm256_mul_ps(row_scale, scale)), bias);
            if col + 8 <= n {
                store8(row, col, y);
            } else {
                let mut last = [0f32; 8];
                store8(&mut last, 0, y);
                row[col..n].copy_from_slice(&last[..n - col]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn case_of(rows: usize, k: usize, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>, usize, usize, usize) {
        let x: Vec<f32> = (0..rows * k).map(|i| ((i * 37 % 101) as f32 - 50.0) / 25.0).collect();
        let w: Vec<f32> = (0..k * n).map(|i| ((i * 53 % 97) as f32 - 48.0) / 40.0).collect();
        let b: Vec<f32> = (0..n).map(|j| j as f32 * 0.01).collect();
        (x, w, b, rows, k, n)
    }

    /// Every instruction set gives the portable integers at its activation levels (so the outputs agree but for the last
    /// rounding of the scaling, fused on AVX-512), and the result is within the quantisation
    /// error of the f32 product (a relative 2 % of the output range here).
    #[test]
    fn every_instruction_set_gives_the_same_integers_close_to_f32() {
        // Odd and even rows; 1 to 4 blocks of 8 columns left after the last whole step of 32.
        for (rows, k, n) in [(7, 38, 37 + 128), (4, 16, 64), (6, 17, 24), (3, 8, 16), (2, 32, 9)] {
            same_integers_close_to_f32(case_of(rows, k, n));
        }
    }

    fn same_integers_close_to_f32((x, w, b, rows, k, n): (Vec<f32>, Vec<f32>, Vec<f32>, usize, usize, usize)) {
        let qw = QuantWeights::new(&w, Some(&b), k, n);
        let mut exact = vec![0f32; rows * n];
        super::super::f32::matmul(Isa::Portable, &x, k, &w, Some(&b), &mut exact);
        let range = exact.iter().fold(0f32, |m, v| m.max(v.abs()));
        let mut acc = vec![0i32; rows * padded_columns(n)];
        for isa in Isa::available() {
            let mut q = vec![0i8; rows * qw.row_len()];
            let mut s = vec![0f32; rows];
            quantize_rows_at(Isa::Portable, activation_levels(isa), &x, k, &mut q, &mut s);
            let (mut q2, mut s2) = (vec![0i8; q.len()], vec![0f32; s.len()]);
            quantize_rows(isa, &x, k, &mut q2, &mut s2);
            assert_eq!((&q2, &s2), (&q, &s), "{isa:?} quantises like the portable path");
            let levels = activation_levels(isa) as i8;
            assert!(q.iter().all(|v| (-levels..=levels).contains(v)) && q.iter().any(|v| v.abs() == levels));
            let mut reference = vec![0f32; rows * n];
            matmul(Isa::Portable, &q, &s, &qw, &mut reference, &mut acc);
            let mut out = vec![0f32; rows * n];
            matmul(isa, &q, &s, &qw, &mut out, &mut acc);
            for (a, b) in out.iter().zip(&reference) {
                assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{isa:?}: {a} against {b}");
            }
            let worst = exact.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            assert!(worst < 0.02 * range, "{isa:?}: {worst} of {range}");
        }
    }

    /// Rows quantised in batches (two whole batches and a part, with zero rows among them) are
    /// the portable path's rows, on every instruction set and row length.
    #[test]
    fn many_rows_quantise_as_the_portable_path_does() {
        for k in [32usize, 38, 8, 3] {
            let rows = 2 * 64 + 21;
            let x: Vec<f32> = (0..rows * k)
                .map(|i| if i / k % 17 == 5 { 0.0 } else { ((i * 71 % 103) as f32 - 51.0) / 13.0 })
                .collect();
            let padded = k.div_ceil(4) * 4;
            for isa in Isa::available() {
                let (mut q, mut s) = (vec![0i8; rows * padded], vec![0f32; rows]);
                quantize_rows_at(Isa::Portable, activation_levels(isa), &x, k, &mut q, &mut s);
                let (mut q2, mut s2) = (vec![1i8; q.len()], vec![0f32; s.len()]);
                quantize_rows(isa, &x, k, &mut q2, &mut s2);
                assert_eq!((&q2, &s2), (&q, &s), "{isa:?}, k = {k}");
            }
        }
    }

    /// A zero row has scale 1 and gives the bias alone.
    #[test]
    fn a_zero_row_gives_the_bias() {
        let qw = QuantWeights::new(&[0.5, -0.25, 1.0, 2.0], Some(&[3.0, 4.0]), 2, 2);
        let (mut q, mut s) = (vec![0i8; 4], vec![0f32; 1]);
        quantize_rows(Isa::detect(), &[0.0, 0.0], 2, &mut q, &mut s);
        let mut out = vec![0f32; 2];
        matmul(Isa::detect(), &q, &s, &qw, &mut out, &mut [0i32; 16]);
        assert_eq!((s[0], out), (1.0, vec![3.0, 4.0]));
    }
}
