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

/// One LSTM step for `rows` sequences of hidden size `h`: the gates (i, f, g, o) are
/// `recurrent [rows, 4h]` plus `input [rows, 4h]` (none at the first step, whose recurrent part
/// is zero: pass the input as `recurrent`); `c [rows, h]` is updated in place and the new
/// hidden state goes to `out [rows, h]`.
/// `c_t = sigmoid(f) c_{t-1} + sigmoid(i) tanh(g)`, `h_t = sigmoid(o) tanh(c_t)`.
#[inline(always)]
pub fn lstm_cell<const FMA: bool>(recurrent: &[f32], input: Option<&[f32]>, c: &mut [f32], out: &mut [f32], h: usize) {
    for (r, (c, o)) in c.chunks_exact_mut(h).zip(out.chunks_exact_mut(h)).enumerate() {
        let [i, f, g, og] = gates(&recurrent[r * 4 * h..(r + 1) * 4 * h], h);
        let (c, o) = (&mut c[..h], &mut o[..h]);
        match input {
            Some(x) => {
                let [xi, xf, xg, xo] = gates(&x[r * 4 * h..(r + 1) * 4 * h], h);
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

#[cfg(test)]
mod tests {
    use super::*;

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
