//! The multimodal decoder, as [`crate::net::decoder`]: nine maneuver modes (or one) of every
//! target stepped together, `[targets * modes, h]` per step.
//!
//! The LSTM's input `[c, e_m]` is the same at every step, so it is projected once, and split:
//! `[c, e_m] W_x + b = (c W_c + b) + W_lat[m / 3] + W_lon[m % 3]`, the context part once per
//! target and the two maneuver rows added per mode. Then per step `r = MLP(GroupNorm(h))`, and
//! at `t_k = 0.2 (k + 1)` s: `mu = v t_k + r[0..2] t_k`, `sigma = exp(clamp(r[2..4], -6, 4))
//! (0.2 + t_k)`, `rho = 0.95 tanh(r[4])`; `P(m) = softmax(c W_lat)[m / 3] softmax(c W_lon)[m % 3]`.

use cogtraj_proto::{FUTURE_STEPS, GaussianStep, STEP_SECONDS, TargetPrediction};

use super::Precision;
use super::attention::relu;
use super::kernels::{Isa, dispatch, math};
use super::linear::{Linear, Work, grow};
use super::lstm::{LstmScratch, Projected, Recurrence};
use super::norm::GroupNorm;
use super::tensors::{EngineError, Tensors};
use crate::net::decoder::{LATERAL, LONGITUDINAL, MODES};

/// Numbers per step: mu_s, mu_d, sigma_s, sigma_d, rho.
const STEP_OUTPUTS: usize = 5;
/// Maneuver one-hot width.
const MANEUVERS: usize = LATERAL + LONGITUDINAL;
/// Rows (target, mode and step) the decoder's head takes at least at a time: whole steps of
/// every target's modes, about 64 KB of hidden states.
const HEAD_ROWS: usize = 512;

/// The decoder.
#[derive(Debug, Clone)]
pub struct Decoder {
    /// `W_lat [d, 3]` and `W_lon [d, 3]` (absent with one mode).
    pub heads: Option<(Linear, Linear)>,
    /// The context rows of the LSTM's input projection, `c W_c + b`: `[d, 4h]`.
    pub context: Linear,
    /// Each mode's maneuver rows of the input projection, summed: `W_lat[m / 3] + W_lon[m % 3]`,
    /// `[9, 4h]` (f32; added per mode; empty with one mode).
    pub mode_rows: Vec<f32>,
    /// The LSTM's recurrence (its input projection is `context` and `mode_rows`).
    pub recurrence: Recurrence,
    /// GroupNorm over the hidden state.
    pub norm: GroupNorm,
    /// MLP hidden layer `[h, h]`.
    pub mlp_in: Linear,
    /// MLP output `[h, 5]`.
    pub mlp_out: Linear,
    /// Modes: 9 or 1.
    pub modes: usize,
}

/// Working memory of the decoder.
#[derive(Debug, Default)]
pub struct DecoderScratch {
    context: Vec<f32>,
    input: Vec<f32>,
    lstm: LstmScratch,
    hidden: Vec<f32>,
    mlp: Vec<f32>,
    r: Vec<f32>,
    logits: Vec<f32>,
}

/// What [`finish_steps`] does to each of a step's outputs: keep it, `exp(clamp(r, -6, 4))` (the
/// sigmas) or `0.95 tanh(r)` (the correlation), for 16 steps in a row (80 values, whole vectors
/// on every instruction set).
const FINISH: [u8; 16 * STEP_OUTPUTS] = {
    let mut kinds = [0; 16 * STEP_OUTPUTS];
    let mut i = 0;
    while i < kinds.len() {
        kinds[i] = match i % STEP_OUTPUTS {
            2 | 3 => 1,
            4 => 2,
            _ => 0,
        };
        i += 1;
    }
    kinds
};

/// Maps the MLP's outputs `r` (`[steps, 5]`: mu_s, mu_d and the raw sigmas and correlation) in
/// place to `[r0, r1, exp(clamp(r2, -6, 4)), exp(clamp(r3, -6, 4)), 0.95 tanh(r4)]`, every
/// value through one lane-wise formula (one `exp` each) so that the compiler vectorises it:
/// the decoder's 14,400 steps at 64 targets, which one at a time took three scalar `exp`s each.
fn finish_steps(isa: Isa, r: &mut [f32]) {
    dispatch!(isa, (r: &mut [f32]) {
        let finish = |v: &mut f32, kind: u8| {
            let x = *v;
            let e = math::exp::<FMA>(if kind == 1 { x.clamp(-6.0, 4.0) } else { 2.0 * x });
            // tanh x = 1 - 2 / (e^{2x} + 1), as `math::tanh`.
            *v = match kind {
                1 => e,
                2 => 0.95 * (1.0 - 2.0 / (e + 1.0)),
                _ => x,
            };
        };
        // Whole chunks of 16 steps, of a length the compiler knows (with `chunks_mut` the pass
        // took half as long again), then the steps after them.
        let mut chunks = r.chunks_exact_mut(FINISH.len());
        for chunk in &mut chunks {
            chunk.iter_mut().zip(FINISH).for_each(|(v, kind)| finish(v, kind));
        }
        chunks.into_remainder().iter_mut().zip(FINISH).for_each(|(v, kind)| finish(v, kind));
    })
}

fn log_softmax(x: &mut [f32]) {
    let max = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let log_total = x.iter().map(|v| (v - max).exp()).sum::<f32>().ln();
    for v in x {
        *v -= max + log_total;
    }
}

impl Decoder {
    /// Reads `decoder.*` for context size `d`, hidden size `h`, GroupNorm `groups`.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(
        t: &Tensors,
        d: usize,
        h: usize,
        groups: usize,
        multimodal: bool,
        p: Precision,
    ) -> Result<Decoder, EngineError> {
        let heads = if multimodal {
            Some((
                t.linear("decoder.lateral", d, LATERAL, true, p)?,
                t.linear("decoder.longitudinal", d, LONGITUDINAL, true, p)?,
            ))
        } else {
            None
        };
        let weight = t.get("decoder.lstm.input.weight", &[d + MANEUVERS, 4 * h])?;
        let bias = t.get("decoder.lstm.input.bias", &[4 * h])?;
        let context = Linear::new(weight[..d * 4 * h].to_vec(), Some(bias), d, 4 * h, p);
        let maneuvers = &weight[d * 4 * h..];
        let mode_rows = if multimodal {
            (0..MODES)
                .flat_map(|mode| {
                    let lateral = &maneuvers[(mode / LONGITUDINAL) * 4 * h..][..4 * h];
                    let longitudinal = &maneuvers[(LATERAL + mode % LONGITUDINAL) * 4 * h..][..4 * h];
                    lateral.iter().zip(longitudinal).map(|(a, c)| a + c)
                })
                .collect()
        } else {
            Vec::new()
        };
        Ok(Decoder {
            heads,
            context,
            mode_rows,
            recurrence: Recurrence::load(t, "decoder.lstm", h, p)?,
            norm: GroupNorm { affine: t.affine("decoder.norm", h)?, groups },
            mlp_in: t.linear("decoder.mlp_in", h, h, true, p)?,
            mlp_out: t.linear("decoder.mlp_out", h, STEP_OUTPUTS, true, p)?,
            modes: if multimodal { MODES } else { 1 },
        })
    }

    /// The modes of every target: `context [b, d]`, `velocity [b, 2]` (m/s), written into
    /// `out[i]` as offsets from target `i`'s current position (metres), with `ids[i]` as agent id.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        isa: Isa,
        context: &[f32],
        velocity: &[f32],
        ids: &[u32],
        out: &mut [TargetPrediction],
        s: &mut DecoderScratch,
        q: &mut Work,
    ) {
        let (d, h, m, steps) = (self.context.k, self.recurrence.d_hidden, self.modes, FUTURE_STEPS);
        let b = context.len() / d;
        let n = b * m;
        grow(&mut s.context, b * 4 * h);
        grow(&mut s.input, n * 4 * h);
        let projected = &mut s.context[..b * 4 * h];
        self.context.forward(isa, context, projected, q);
        let input = &mut s.input[..n * 4 * h];
        for i in 0..b {
            for mode in 0..m {
                let row = &mut input[(i * m + mode) * 4 * h..(i * m + mode + 1) * 4 * h];
                let context = &projected[i * 4 * h..(i + 1) * 4 * h];
                if m == MODES {
                    let maneuver = &self.mode_rows[mode * 4 * h..(mode + 1) * 4 * h];
                    for ((v, c), a) in row.iter_mut().zip(context).zip(maneuver) {
                        *v = c + a;
                    }
                } else {
                    row.copy_from_slice(context);
                }
            }
        }
        grow(&mut s.hidden, steps * n * h);
        let hidden = &mut s.hidden[..steps * n * h];
        self.recurrence.run(isa, Projected::Constant(input), n, steps, Some(&mut *hidden), &mut s.lstm, q);
        // The head, a few steps' rows at a time (every kernel is row by row: the same numbers),
        // so that each chunk's hidden states, MLP activations and outputs stay in the core's
        // caches: all 25 steps at once are 1.8 MB at 64 targets, past a core's L2.
        let chunk = n * HEAD_ROWS.div_ceil(n).min(steps);
        grow(&mut s.mlp, chunk * h);
        grow(&mut s.r, steps * n * STEP_OUTPUTS);
        let r = &mut s.r[..steps * n * STEP_OUTPUTS];
        for (hidden, r) in hidden.chunks_mut(chunk * h).zip(r.chunks_mut(chunk * STEP_OUTPUTS)) {
            let mlp = &mut s.mlp[..hidden.len()];
            self.norm.forward(isa, hidden);
            self.mlp_in.forward(isa, hidden, mlp, q);
            relu(mlp);
            self.mlp_out.forward(isa, mlp, r, q);
        }
        finish_steps(isa, r);

        grow(&mut s.logits, b * MANEUVERS);
        let logits = &mut s.logits[..b * MANEUVERS];
        if let Some((lateral, longitudinal)) = &self.heads {
            for i in 0..b {
                let c = &context[i * d..(i + 1) * d];
                let (lat, lon) = logits[i * MANEUVERS..(i + 1) * MANEUVERS].split_at_mut(LATERAL);
                lateral.forward(isa, c, lat, q);
                longitudinal.forward(isa, c, lon, q);
                log_softmax(lat);
                log_softmax(lon);
            }
        }
        for (i, (p, &id)) in out.iter_mut().zip(ids).enumerate().take(b) {
            p.reset(id, m as u32);
            let v = [velocity[i * 2], velocity[i * 2 + 1]];
            for mode in 0..m {
                p.probabilities[mode] = if m == MODES {
                    let l = &logits[i * MANEUVERS..(i + 1) * MANEUVERS];
                    (l[mode / LONGITUDINAL] + l[LATERAL + mode % LONGITUDINAL]).exp()
                } else {
                    1.0
                };
                for k in 0..steps {
                    let t = (k + 1) as f32 * STEP_SECONDS;
                    let r = &r[(k * n + i * m + mode) * STEP_OUTPUTS..][..STEP_OUTPUTS];
                    let spread = t + STEP_SECONDS;
                    p.modes[mode][k] = GaussianStep {
                        mu_s: v[0] * t + r[0] * t,
                        mu_d: v[1] * t + r[1] * t,
                        sigma_s: r[2] * spread,
                        sigma_d: r[3] * spread,
                        rho: r[4],
                    };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On every instruction set, the steps' outputs are finished as the formulas say (the
    /// sigmas' clamp included), within f32 rounding, over whole vectors of 16 steps and the
    /// steps left after them.
    #[test]
    fn every_instruction_set_finishes_the_steps_by_the_formulas() {
        let raw: Vec<f32> = (0..37 * STEP_OUTPUTS).map(|i| ((i * 37 % 101) as f32 - 50.0) / 6.0).collect();
        for isa in Isa::available() {
            let mut r = raw.clone();
            finish_steps(isa, &mut r);
            for (k, (got, x)) in r.chunks_exact(STEP_OUTPUTS).zip(raw.chunks_exact(STEP_OUTPUTS)).enumerate() {
                let want = [x[0], x[1], x[2].clamp(-6.0, 4.0).exp(), x[3].clamp(-6.0, 4.0).exp(), 0.95 * x[4].tanh()];
                for (g, w) in got.iter().zip(want) {
                    assert!((g - w).abs() <= 1e-6 * w.abs().max(1.0), "{isa:?}, step {k}: {got:?} against {want:?}");
                }
            }
        }
    }
}
