//! Element-wise functions in branch-free forms the compiler vectorises: `exp` (a Cephes-style
//! polynomial, within 2 ulp of `f32::exp` over `[-87, 88]`), and from it `sigmoid` and `tanh`;
//! the LSTM cell update, and the multiply-add every kernel uses.

/// `acc + a * b`, fused into one instruction where `FMA` says the CPU has it (elsewhere
/// `mul_add` would be a slow library call).
#[inline(always)]
pub fn madd<const FMA: bool>(acc: f32, a: f32, b: f32) -> f32 {
    if FMA { a.mul_add(b, acc) } else { acc + a * b }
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
    let n = (x * LOG2E).round();
    let r = madd::<FMA>(madd::<FMA>(x, n, -LN2_HI), n, -LN2_LO);
    let mut p = 1.987_569_1e-4f32;
    p = madd::<FMA>(1.398_199_9e-3, p, r);
    p = madd::<FMA>(8.333_452e-3, p, r);
    p = madd::<FMA>(4.166_579_6e-2, p, r);
    p = madd::<FMA>(1.666_666_5e-1, p, r);
    p = madd::<FMA>(0.5, p, r);
    let e_r = madd::<FMA>(r + 1.0, p, r * r);
    let two_n = f32::from_bits(((n as i32 + 127) as u32) << 23);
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

/// One LSTM step for `rows` sequences of hidden size `h`: `gates [rows, 4h]` (i, f, g, o,
/// already summed), `c [rows, h]` updated in place, the new hidden state into `out [rows, h]`.
/// `c_t = sigmoid(f) c_{t-1} + sigmoid(i) tanh(g)`, `h_t = sigmoid(o) tanh(c_t)`.
#[inline(always)]
pub fn lstm_cell<const FMA: bool>(gates: &[f32], c: &mut [f32], out: &mut [f32], h: usize) {
    for ((g, c), o) in gates.chunks_exact(4 * h).zip(c.chunks_exact_mut(h)).zip(out.chunks_exact_mut(h)) {
        let (i, rest) = g.split_at(h);
        let (f, rest) = rest.split_at(h);
        let (gg, og) = rest.split_at(h);
        for j in 0..h {
            let cell = madd::<FMA>(sigmoid::<FMA>(f[j]) * c[j], sigmoid::<FMA>(i[j]), tanh::<FMA>(gg[j]));
            c[j] = cell;
            o[j] = sigmoid::<FMA>(og[j]) * tanh::<FMA>(cell);
        }
    }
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
