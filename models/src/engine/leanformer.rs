//! The Interaction-Aware Leanformer, as [`crate::net::leanformer`]: each row's three tokens
//! fused, `z = [b, q, p] W_z`; then only the target asks: `u = LayerNorm(z_0 + MHA(z_0, Z, Z))`,
//! `c = LayerNorm(u + FFN(u))`, linear in the agents of a window.

use super::Precision;
use super::attention::{Mha, MhaScratch, relu};
use super::input::Packed;
use super::kernels::Isa;
use super::linear::{Linear, Work, grow};
use super::norm::LayerNorm;
use super::tensors::{EngineError, Tensors};

/// The Leanformer.
#[derive(Debug, Clone)]
pub struct Leanformer {
    /// `W_z`: `[streams * d, d]`.
    pub fuse: Linear,
    /// The target's attention over its window.
    pub attention: Mha,
    /// LayerNorm after attention.
    pub norm_attention: LayerNorm,
    /// FFN hidden layer `[d, 2d]`.
    pub ffn_in: Linear,
    /// FFN output `[2d, d]`.
    pub ffn_out: Linear,
    /// LayerNorm after the FFN.
    pub norm_ffn: LayerNorm,
}

/// Working memory of the Leanformer.
#[derive(Debug, Default)]
pub struct LeanformerScratch {
    targets: Vec<f32>,
    attention: MhaScratch,
    a: Vec<f32>,
    wide: Vec<f32>,
}

impl Leanformer {
    /// Reads `interaction.*` for `streams` concatenated token streams.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, streams: usize, d: usize, heads: usize, p: Precision) -> Result<Leanformer, EngineError> {
        Ok(Leanformer {
            fuse: t.linear("interaction.fuse", streams * d, d, true, p)?,
            attention: Mha::load(t, "interaction.attention", d, heads, p)?,
            norm_attention: LayerNorm(t.affine("interaction.norm_attention", d)?),
            ffn_in: t.linear("interaction.ffn_in", d, 2 * d, true, p)?,
            ffn_out: t.linear("interaction.ffn_out", 2 * d, d, true, p)?,
            norm_ffn: LayerNorm(t.affine("interaction.norm_ffn", d)?),
        })
    }

    /// The fused tokens of the concatenated streams `streams [rows, streams * d]` into
    /// `out [rows, d]`.
    pub fn fuse(&self, isa: Isa, streams: &[f32], out: &mut [f32], q: &mut Work) {
        self.fuse.forward(isa, streams, out, q);
    }

    /// Each window's context `out [windows, d]` from the fused tokens `tokens [rows, d]`; with
    /// `interact` false (ablation D) the target's own token.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        isa: Isa,
        input: &Packed,
        tokens: &[f32],
        interact: bool,
        out: &mut [f32],
        s: &mut LeanformerScratch,
        q: &mut Work,
    ) {
        let (b, d) = (input.windows, self.fuse.n);
        grow(&mut s.targets, b * d);
        let targets = &mut s.targets[..b * d];
        for i in 0..b {
            let at = input.offsets[i];
            targets[i * d..(i + 1) * d].copy_from_slice(&tokens[at * d..(at + 1) * d]);
        }
        if !interact {
            out.copy_from_slice(targets);
            return;
        }
        grow(&mut s.a, b * d);
        grow(&mut s.wide, b * 2 * d);
        let a = &mut s.a[..b * d];
        self.attention.forward(isa, targets, tokens, |i| input.window(i), a, &mut s.attention, q);
        for (a, t) in a.iter_mut().zip(targets.iter()) {
            *a += t;
        }
        self.norm_attention.forward(isa, a);
        let wide = &mut s.wide[..b * 2 * d];
        self.ffn_in.forward(isa, a, wide, q);
        relu(wide);
        self.ffn_out.forward(isa, wide, out, q);
        for (o, u) in out.iter_mut().zip(a.iter()) {
            *o += u;
        }
        self.norm_ffn.forward(isa, out);
    }
}
