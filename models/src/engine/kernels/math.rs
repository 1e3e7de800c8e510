//! Element-wise functions in branch-free forms the compiler vectorises: `exp` (a Cephes-style
//! polynomial, within 2 ulp of `f32::exp` over `[-87, 88]`), and from it `sigmoid` and `tanh`;
//! the LSTM cell update, and the multiply-add every kernel uses.

/// `acc + a * b`, fused into one instruction where `FMA` says the CPU has it (elsewhere
/// `mul_add` would be a slow library call).
#[inline(always)]
pub fn madd<const FMA: bool>(acc: f32, a: f32, b: f32) -> f32 {
    if FMA { a.mul_add(b, acc) } else { acc + a * b }
}

/// `1.5 * 2^23`: adding it rounds an `f32` below `2^22` in magnitude to an integer (to nearest,
/// ties to even) and leaves that integer in the low mantissa bits; plain arithmetic, so it
/// vectorises on every instruction set (`f32::round` is a library call on baseline x86-64).
const ROUNDER: f32 = 12_582_912.0;

/// `x` rounded to the nearest integer, as an `f32` and as its `i32`, for `|x| < 2^22`.
#[inline(always)]
pub fn round(x: f32) -> (f32, i32) {
    let t = x + ROUNDER;
    (t - ROUNDER, t.to_bits() as i32 - ROUNDER.to_bits() as i32)
}

/// `e^x`, branch-free: `x = n ln 2 + r` with `|r| <= ln 2 / 2`, a degree-6 polynomial for
/// `e^r`, and `2^n` built in the exponent bits. Inputs are clamped to `[-87.3, 88.3]`, so the
/// result is finite and positive for every finite input (0 and infinity map to those limits).
#[inline(always)]
pub fn exp<const FMA: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split in two so that `n * LN2_HI` is exact.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.3, 88.3);
    let (n, bits) = round(x * LOG2E);
    let r = madd::<FMA>(madd::<FMA>(x, n, -LN2_HI), n, -LN2_LO);
    let mut p = 1.987_569_1e-4f32;
    p = madd::<FMA>(1.398_199_9e-3, p, r);
    p = madd::<FMA>(8.333_452e-3, p, r);
    p = madd::<FMA>(4.166_579_6e-2, p, r);
    p = madd::<FMA>(1.666_666_5e-1, p, r);
    p = madd::<FMA>(0.5, p, r);
    let e_r = madd::<FMA>(r + 1.0, p, r * r);
    let two_n = f32::from_bits(((bits + 127) as u32) << 23);
    e_r * two_n
}

/// `1 / (1 + e^-x)`.
#[inline(always)]
pub fn sigmoid<const FMA: bool>(x: f32) -> f32 {
    1.0 / (1.0 + exp::<FMA>(-x))
}

/// `tanh x = 1 - 2 / (e^{2x} + 1)` (absolute error below 1e-7).
#[inline(always)]
pub fn tanh<const FMA: bool>(x: f32) -> f32 {
    1.0 - 2.0 / (exp::<FMA>(2.0 * x) + 1.0)
}

/// `sum f(a[i], b[i])` (for `a` and `b` of one length): in 8 lanes, then the lanes pairwise,
/// when the length is a multiple of 8 (an order the compiler vectorises), else in order.
#[inline(always)]
pub fn sum_lanes(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
    if !a.len().is_multiple_of(8) {
        return a.iter().zip(b).map(|(&x, &y)| f(x, y)).sum();
    }
    let mut lanes = [0f32; 8];
    for (x, y) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for ((l, &x), &y) in lanes.iter_mut().zip(x).zip(y) {
            *l += f(x, y);
        }
    }
    let four: [f32; 4] = std::array::from_fn(|i| lanes[i] + lanes[i + 4]);
    (four[0] + four[2]) + (four[1] + four[3])
}

/// Each row's input part of an LSTM step's gates, `[4h]` per row, which the cell adds to the
/// recurrent part as it reads it: no input, `[rows, 4h]` in one slice (`Option<&[f32]>`), or
/// rows found elsewhere (the projection rings of a step cache). Reading each row where it is
/// saves a pass that would first add the rows into the gates.
pub trait StepInput {
    /// Row `r`'s `width` inputs; `None` when there is nothing to add.
    fn row(&self, r: usize, width: usize) -> Option<&[f32]>;
}

impl StepInput for Option<&[f32]> {
    #[inline(always)]
    fn row(&self, r: usize, width: usize) -> Option<&[f32]> {
        self.map(|x| &x[r * width..(r + 1) * width])
    }
}

/// One LSTM step for `rows` sequences of hidden size `h`: the gates (i, f, g, o) are
/// `recurrent [rows, 4h]` plus each row's `input` (none at the first step, whose recurrent part
/// is zero: pass the input as `recurrent`); `c [rows, h]` is updated in place and the new
/// hidden state goes to `out [rows, h]`.
/// `c_t = sigmoid(f) c_{t-1} + sigmoid(i) tanh(g)`, `h_t = sigmoid(o) tanh(c_t)`.
#[inline(always)]
pub fn lstm_cell<const FMA: bool>(
    recurrent: &[f32],
    input: &(impl StepInput + ?Sized),
    c: &mut [f32],
    out: &mut [f32],
    h: usize,
) {
    for (r, (c, o)) in c.chunks_exact_mut(h).zip(out.chunks_exact_mut(h)).enumerate() {
        let [i, f, g, og] = gates(&recurrent[r * 4 * h..(r + 1) * 4 * h], h);
        let (c, o) = (&mut c[..h], &mut o[..h]);
        match input.row(r, 4 * h) {
            Some(x) => {
                let [xi, xf, xg, xo] = gates(x, h);
                for j in 0..h {
                    (c[j], o[j]) = cell_unit::<FMA>([i[j] + xi[j], f[j] + xf[j], g[j] + xg[j], og[j] + xo[j]], c[j]);
                }
            }
            None => {
                for j in 0..h {
                    (c[j], o[j]) = cell_unit::<FMA>([i[j], f[j], g[j], og[j]], c[j]);
                }
            }
        }
    }
}

/// The four gates of one row as slices of length `h`, so that the unit loop vectorises.
#[inline(always)]
fn gates(row: &[f32], h: usize) -> [&[f32]; 4] {
    std::array::from_fn(|k| &row[k * h..(k + 1) * h])
}

/// One unit: gates `[i, f, g, o]` and the previous cell value -> the new cell and hidden values.
#[inline(always)]
fn cell_unit<const FMA: bool>([i, f, g, o]: [f32; 4], c: f32) -> (f32, f32) {
    let cell = madd::<FMA>(sigmoid::<FMA>(f) * c, sigmoid::<FMA>(i), tanh::<FMA>(g));
    (cell, sigmoid::<FMA>(o) * tanh::<FMA>(cell))
}

/// AVX-512 and AVX2 forms of the element-wise functions, for the LSTM cell: `2^x` with
/// `vscalefps` (AVX-512) or built in the exponent bits (AVX2), and the reciprocal of `sigmoid`
/// from `vrcp14ps` or `vrcpps` and one Newton step (relative errors near `2^-28` and `2^-22`)
/// instead of a division, whose throughput is a tenth of a multiply's. The cells come in two
/// accuracies: full (f32 engines) and `RELAXED` (int8 engines: a degree-3 polynomial and the
/// reciprocal estimate alone, relative errors near `1e-4`).
#[cfg(target_arch = "x86_64")]
pub mod x86 {
    use std::arch::x86_64::*;

    /// `2^r` for `|r| <= 1/2`: the degree-5 polynomial of least relative error (a Remez fit with
    /// the constant term held at the `f32` next above 1, which its optimum rounds to), highest
    /// power first for Horner's rule. Its relative error is below `1.4e-7` with the coefficients
    /// in `f32`: smaller than that of the degree-6 Taylor polynomial, for one multiply-add less.
    const EXP2_MINIMAX: [f32; 6] = [1.365_022_6e-3, 9.684_677e-3, 5.549_711e-2, 0.240_219_2, 0.693_147_4, 1.000_000_1];

    /// `2^r` for `|r| <= 1/2` to degree 3 (least relative error, `7.5e-5`): the relaxed cells'
    /// polynomial, highest power first.
    const EXP2_RELAXED: [f32; 4] = [0.055_171_67, 0.242_611_13, 0.693_260_97, 0.999_928_06];

    /// `-log2 e`: `e^-x = 2^(x NEG_LOG2E)`.
    const NEG_LOG2E: f32 = -std::f32::consts::LOG2_E;

    /// `1 / (1 + 2^(x k))` on 16 lanes: the sigmoid of `x` for `k = -log2 e`, and of `2x` for
    /// twice that (so `tanh` needs no multiply of its own). `RELAXED` (the int8 engine's cells):
    /// the degree-3 polynomial and the reciprocal estimate without its Newton step, a relative
    /// error near `1e-4` (`2^-14` from `vrcp14ps`), far inside the int8 activations' own.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn sigmoid_of_scaled<const RELAXED: bool>(x: __m512, k: f32) -> __m512 {
        // 2^t by `scalef`, which saturates to 0 or infinity far out, where the reciprocal
        // estimate gives the sigmoid's limits 1 and 0. The Newton step would turn `1 / inf` into
        // NaN, so the exact cells keep t within [-100, 100]; the relaxed ones save the clamp.
        let t = _mm512_mul_ps(x, _mm512_set1_ps(k));
        let t =
            if RELAXED { t } else { _mm512_min_ps(_mm512_max_ps(t, _mm512_set1_ps(-100.0)), _mm512_set1_ps(100.0)) };
        let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(t);
        let r = _mm512_sub_ps(t, n);
        let table: &[f32] = if RELAXED { &EXP2_RELAXED } else { &EXP2_MINIMAX };
        let mut p = _mm512_set1_ps(table[0]);
        for c in &table[1..] {
            p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(*c));
        }
        let a = _mm512_add_ps(_mm512_set1_ps(1.0), _mm512_scalef_ps(p, n));
        let y = _mm512_rcp14_ps(a);
        if RELAXED { y } else { _mm512_mul_ps(y, _mm512_fnmadd_ps(a, y, _mm512_set1_ps(2.0))) }
    }

    /// `1 / (1 + e^-x)` on 16 lanes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn sigmoid<const RELAXED: bool>(x: __m512) -> __m512 {
        sigmoid_of_scaled::<RELAXED>(x, NEG_LOG2E)
    }

    /// `tanh x = 2 sigmoid(2x) - 1` on 16 lanes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn tanh<const RELAXED: bool>(x: __m512) -> __m512 {
        let s = sigmoid_of_scaled::<RELAXED>(x, 2.0 * NEG_LOG2E);
        _mm512_fmsub_ps(_mm512_set1_ps(2.0), s, _mm512_set1_ps(1.0))
    }

    /// [`super::lstm_cell`] for hidden sizes that are a multiple of 16, 16 units to a vector.
    ///
    /// # Panics
    /// If `h` is not a multiple of 16 or the lengths do not fit.
    ///
    /// # Safety
    /// Call only where the CPU has AVX-512F (`Isa::detect` gave `Avx512Vnni`).
    #[target_feature(enable = "avx512f")]
    pub fn lstm_cell<const RELAXED: bool>(
        recurrent: &[f32],
        input: &(impl super::StepInput + ?Sized),
        c: &mut [f32],
        out: &mut [f32],
        h: usize,
    ) {
        assert!(h.is_multiple_of(16) && recurrent.len() >= c.len() * 4 && out.len() >= c.len(), "cell shapes");
        // Every row's units, 16 at a time, by pointer within the lengths checked above (a row's
        // input within the `4h` of its slice). As a function of its own per 16 units, with
        // bounds checks, this was not inlined; one loop without the calls and checks is a few
        // per cent faster.
        let recurrent = recurrent.as_ptr();
        for r in 0..c.len() / h {
            let x = input.row(r, 4 * h).map(|x| {
                assert!(x.len() >= 4 * h, "cell input shapes");
                x.as_ptr()
            });
            for j in (0..h).step_by(16) {
                // SAFETY: row `r`'s gate `k` of units `j .. j + 16` starts at `4 h r + k h + j`,
                // within the `4 c.len()` values of `recurrent`, and at `k h + j` of the row's
                // input; its cell values and outputs at `h r + j`, within the `c.len()` of `c`
                // and `out`.
                unsafe {
                    let gate = |k: usize| {
                        let g = _mm512_loadu_ps(recurrent.add(r * 4 * h + k * h + j));
                        match x {
                            Some(x) => _mm512_add_ps(g, _mm512_loadu_ps(x.add(k * h + j))),
                            None => g,
                        }
                    };
                    let (i, f, g, o) = (
                        sigmoid::<RELAXED>(gate(0)),
                        sigmoid::<RELAXED>(gate(1)),
                        tanh::<RELAXED>(gate(2)),
                        sigmoid::<RELAXED>(gate(3)),
                    );
                    let at = r * h + j;
                    let cell = _mm512_fmadd_ps(f, _mm512_loadu_ps(c.as_ptr().add(at)), _mm512_mul_ps(i, g));
                    _mm512_storeu_ps(c.as_mut_ptr().add(at), cell);
                    // The output gate waits in `out` for the second pass.
                    _mm512_storeu_ps(out.as_mut_ptr().add(at), o);
                }
            }
        }
        // h = o tanh(c) apart from the gates, as in `lstm_cell_avx2`.
        for (c, out) in c.chunks_exact(16).zip(out.chunks_exact_mut(16)) {
            let (c, out): (&[f32; 16], &mut [f32; 16]) =
                (c.try_into().expect("16 lanes"), out.try_into().expect("16 lanes"));
            // SAFETY: 16 readable f32 each, and 16 writable.
            unsafe {
                let hidden = _mm512_mul_ps(_mm512_loadu_ps(out.as_ptr()), tanh::<RELAXED>(_mm512_loadu_ps(c.as_ptr())));
                _mm512_storeu_ps(out.as_mut_ptr(), hidden);
            }
        }
    }

    /// The sums of the eight lanes of each of `v`, `[sum v0, sum v1, sum v2, sum v3]`: one tree of
    /// horizontal adds for the four.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn sums(v: [__m256; 4]) -> __m128 {
        let t = _mm256_hadd_ps(_mm256_hadd_ps(v[0], v[1]), _mm256_hadd_ps(v[2], v[3]));
        _mm_add_ps(_mm256_castps256_ps128(t), _mm256_extractf128_ps::<1>(t))
    }

    /// Each of the four lanes of `x` in all eight lanes of its own vector.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn broadcast_lanes(x: __m128) -> [__m256; 4] {
        [
            _mm256_broadcastss_ps(x),
            _mm256_broadcastss_ps(_mm_permute_ps::<0x55>(x)),
            _mm256_broadcastss_ps(_mm_permute_ps::<0xaa>(x)),
            _mm256_broadcastss_ps(_mm_permute_ps::<0xff>(x)),
        ]
    }

    /// The eight f32 at `v[at..at + 8]`.
    #[inline]
    #[target_feature(enable = "avx")]
    pub(crate) fn load8(v: &[f32], at: usize) -> __m256 {
        let v: &[f32; 8] = v[at..at + 8].try_into().expect("8 lanes");
        // SAFETY: 8 readable f32.
        unsafe { _mm256_loadu_ps(v.as_ptr()) }
    }

    /// `x` into `v[at..at + 8]`.
    #[inline]
    #[target_feature(enable = "avx")]
    pub(crate) fn store8(v: &mut [f32], at: usize, x: __m256) {
        let v: &mut [f32; 8] = (&mut v[at..at + 8]).try_into().expect("8 lanes");
        // SAFETY: 8 writable f32.
        unsafe { _mm256_storeu_ps(v.as_mut_ptr(), x) };
    }

    /// [`sigmoid_of_scaled`] on 8 lanes (AVX2 and FMA), `2^n` built in the exponent bits;
    /// `RELAXED` as there (`vrcpps` alone: a relative error up to `3.7e-4`).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn sigmoid_of_scaled8<const RELAXED: bool>(x: __m256, k: f32) -> __m256 {
        let t = _mm256_mul_ps(x, _mm256_set1_ps(k));
        let t = _mm256_min_ps(_mm256_max_ps(t, _mm256_set1_ps(-100.0)), _mm256_set1_ps(100.0));
        let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(t);
        let r = _mm256_sub_ps(t, n);
        let table: &[f32] = if RELAXED { &EXP2_RELAXED } else { &EXP2_MINIMAX };
        let mut p = _mm256_set1_ps(table[0]);
        for c in &table[1..] {
            p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(*c));
        }
        // 2^n for n in [-100, 100]: a normal float, its exponent field n + 127.
        let two_n = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(
            _mm256_cvtps_epi32(n),
            _mm256_set1_epi32(127),
        )));
        let a = _mm256_fmadd_ps(p, two_n, _mm256_set1_ps(1.0));
        let y = _mm256_rcp_ps(a);
        if RELAXED { y } else { _mm256_mul_ps(y, _mm256_fnmadd_ps(a, y, _mm256_set1_ps(2.0))) }
    }

    /// `1 / (1 + e^-x)` on 8 lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn sigmoid8<const RELAXED: bool>(x: __m256) -> __m256 {
        sigmoid_of_scaled8::<RELAXED>(x, NEG_LOG2E)
    }

    /// `tanh x = 2 sigmoid(2x) - 1` on 8 lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn tanh8<const RELAXED: bool>(x: __m256) -> __m256 {
        let s = sigmoid_of_scaled8::<RELAXED>(x, 2.0 * NEG_LOG2E);
        _mm256_fmsub_ps(_mm256_set1_ps(2.0), s, _mm256_set1_ps(1.0))
    }

    /// [`super::lstm_cell`] for hidden sizes that are a multiple of 8, on AVX2 and FMA.
    ///
    /// # Panics
    /// If `h` is not a multiple of 8 or the lengths do not fit.
    ///
    /// # Safety
    /// Call only where the CPU has AVX2 and FMA (`Isa::detect` gave `Avx2` or better).
    #[target_feature(enable = "avx2,fma")]
    pub fn lstm_cell_avx2<const RELAXED: bool>(
        recurrent: &[f32],
        input: &(impl super::StepInput + ?Sized),
        c: &mut [f32],
        out: &mut [f32],
        h: usize,
    ) {
        assert!(h.is_multiple_of(8) && recurrent.len() >= c.len() * 4 && out.len() >= c.len(), "cell shapes");
        let (load, store) = (load8, store8);
        for r in 0..c.len() / h {
            let x = input.row(r, 4 * h);
            for j in (0..h).step_by(8) {
                let gate = |k: usize| {
                    let g = load(recurrent, r * 4 * h + k * h + j);
                    match x {
                        Some(x) => _mm256_add_ps(g, load(x, k * h + j)),
                        None => g,
                    }
                };
                let (i, f, g, o) = (
                    sigmoid8::<RELAXED>(gate(0)),
                    sigmoid8::<RELAXED>(gate(1)),
                    tanh8::<RELAXED>(gate(2)),
                    sigmoid8::<RELAXED>(gate(3)),
                );
                let at = r * h + j;
                let cell = _mm256_fmadd_ps(f, load(c, at), _mm256_mul_ps(i, g));
                store(c, at, cell);
                // The output gate waits in `out` for the second pass.
                store(out, at, o);
            }
        }
        // h = o tanh(c) apart from the gates: each tanh depends on the whole of its unit's
        // gates, and in one pass it left the gates of the next units waiting behind it.
        for at in (0..c.len()).step_by(8) {
            let hidden = _mm256_mul_ps(load(out, at), tanh8::<RELAXED>(load(c, at)));
            store(out, at, hidden);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The x86 cells and the tolerance each keeps against the portable cell: AVX2 and AVX-512,
    /// exact and relaxed (the int8 engine's).
    const X86_CELLS: [(&str, f32); 4] =
        [("avx2", 1e-6), ("avx2, relaxed", 2e-3), ("avx512", 1e-6), ("avx512, relaxed", 2e-3)];

    /// Runs x86 cell `k` of [`X86_CELLS`] when the CPU has it; returns whether it ran.
    fn run_x86_cell(
        k: usize,
        gates: &[f32],
        input: &(impl StepInput + ?Sized),
        c: &mut [f32],
        out: &mut [f32],
        h: usize,
    ) -> bool {
        use crate::engine::Isa;
        let isa = Isa::detect();
        if isa == Isa::Portable || (k >= 2 && isa != Isa::Avx512Vnni) {
            return false;
        }
        // SAFETY: each cell runs only where the CPU has its features (checked above).
        unsafe {
            match k {
                0 => x86::lstm_cell_avx2::<false>(gates, input, c, out, h),
                1 => x86::lstm_cell_avx2::<true>(gates, input, c, out, h),
                2 => x86::lstm_cell::<false>(gates, input, c, out, h),
                _ => x86::lstm_cell::<true>(gates, input, c, out, h),
            }
        }
        true
    }

    /// Runs every x86 cell this CPU has on `gates`, `input` and the cell state `c0`, and checks
    /// that its cell states and outputs are finite and the portable cell's within its tolerance
    /// (1e-6, and 2e-3 relaxed: the int8 engine's; relative above 1). Checks nothing, and says
    /// so, where the CPU has neither AVX2 nor AVX-512.
    fn check_x86_cells(gates: &[f32], input: Option<&[f32]>, c0: &[f32], h: usize) {
        let (mut c, mut out) = (c0.to_vec(), vec![0f32; c0.len()]);
        lstm_cell::<false>(gates, &input, &mut c, &mut out, h);
        for (k, (name, tolerance)) in X86_CELLS.into_iter().enumerate() {
            let (mut c2, mut out2) = (c0.to_vec(), vec![0f32; c0.len()]);
            if !run_x86_cell(k, gates, &input, &mut c2, &mut out2, h) {
                eprintln!("skipped {name}: not on this CPU");
                continue;
            }
            for (a, b) in c.iter().zip(c2).chain(out.iter().zip(out2)) {
                assert!(
                    b.is_finite() && (a - b).abs() <= tolerance * a.abs().max(1.0),
                    "{name}, h {h}: {a} against {b} ({tolerance})"
                );
            }
        }
    }

    /// The AVX-512 and AVX2 cells give the portable cell's numbers, each where the CPU has it,
    /// on hidden sizes 16 and 32 and with and without an input part.
    #[test]
    fn the_x86_cells_match_the_portable_cell() {
        for (h, with_input) in [(16, true), (32, true), (32, false), (48, true)] {
            let rows = 3;
            let gates: Vec<f32> = (0..rows * 4 * h).map(|i| ((i * 37 % 101) as f32 - 50.0) / 6.0).collect();
            let input: Vec<f32> = (0..rows * 4 * h).map(|i| ((i * 53 % 97) as f32 - 48.0) / 9.0).collect();
            let c0: Vec<f32> = (0..rows * h).map(|i| ((i * 29 % 31) as f32 - 15.0) / 5.0).collect();
            check_x86_cells(&gates, with_input.then_some(&input[..]), &c0, h);
        }
    }

    /// Far out (gates of hundreds to 1e30), every x86 cell still gives the portable cell's
    /// numbers, the sigmoids' and tanh's limits: none overflows into NaN or infinity, clamped
    /// (the exact cells) or not (the relaxed ones, whose `scalef` saturates).
    #[test]
    fn the_x86_cells_reach_their_limits_far_out() {
        let (h, rows) = (16, 2);
        let far = [1e30f32, -1e30, 200.0, -200.0, 1e4, -1e4, 90.0, -90.0];
        let gates: Vec<f32> =
            (0..rows * 4 * h).map(|i| far[i % far.len()] * if i / 8 % 2 == 0 { 1.0 } else { -1.0 }).collect();
        let c0: Vec<f32> = (0..rows * h).map(|i| (i as f32 - 16.0) / 4.0).collect();
        check_x86_cells(&gates, None, &c0, h);
    }

    /// Rows of `4h` inputs kept in reverse order, as a step cache's rings keep rows apart.
    struct Reversed<'a>(&'a [f32], usize);

    impl StepInput for Reversed<'_> {
        fn row(&self, r: usize, width: usize) -> Option<&[f32]> {
            let at = (self.1 - 1 - r) * width;
            Some(&self.0[at..at + width])
        }
    }

    /// Every cell (portable, and each x86 one the CPU has) gives bit for bit the same numbers
    /// whether each row's input is found where it lies (a cache's rings) or in one slice.
    #[test]
    fn a_cell_reads_rows_where_they_lie_as_it_reads_one_slice() {
        let (rows, h) = (5, 32);
        let gates: Vec<f32> = (0..rows * 4 * h).map(|i| ((i * 37 % 101) as f32 - 50.0) / 6.0).collect();
        let input: Vec<f32> = (0..rows * 4 * h).map(|i| ((i * 53 % 97) as f32 - 48.0) / 9.0).collect();
        let reversed: Vec<f32> = input.chunks_exact(4 * h).rev().flatten().copied().collect();
        let c0: Vec<f32> = (0..rows * h).map(|i| ((i * 29 % 31) as f32 - 15.0) / 5.0).collect();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let run = |k: Option<usize>, input: &dyn StepInput| {
            let (mut c, mut out) = (c0.clone(), vec![0f32; c0.len()]);
            let ran = match k {
                None => {
                    lstm_cell::<true>(&gates, input, &mut c, &mut out, h);
                    true
                }
                Some(k) => run_x86_cell(k, &gates, input, &mut c, &mut out, h),
            };
            ran.then(|| (bits(&c), bits(&out)))
        };
        for k in std::iter::once(None).chain((0..X86_CELLS.len()).map(Some)) {
            let one_slice = run(k, &Some(&input[..]));
            let apart = run(k, &Reversed(&reversed, rows));
            assert_eq!(one_slice, apart, "cell {k:?}");
            assert!(k.is_some() || one_slice.is_some(), "the portable cell always runs");
        }
    }

    #[test]
    fn exp_sigmoid_and_tanh_match_the_standard_library() {
        let mut worst = [0f32; 3];
        for k in -20_000..=20_000 {
            let x = k as f32 * 4e-3;
            let e = (exp::<false>(x) - x.exp()).abs() / x.exp();
            let s = (sigmoid::<true>(x) - 1.0 / (1.0 + (-x).exp())).abs();
            let t = (tanh::<false>(x) - x.tanh()).abs();
            worst = [worst[0].max(e), worst[1].max(s), worst[2].max(t)];
        }
        assert!(worst[0] < 5e-7 && worst[1] < 2e-7 && worst[2] < 3e-7, "{worst:?}");
        assert!(exp::<true>(1e6).is_finite() && exp::<true>(-1e6) > 0.0);
        assert!((tanh::<true>(40.0) - 1.0).abs() < 1e-7 && (tanh::<true>(-40.0) + 1.0).abs() < 1e-7);
    }
}
