//! The inference engine: the cognitive network of [`crate::net`] on host memory, in f32 or int8,
//! for serving. It loads the same weights (`model.safetensors`, sizes from the model card) and
//! mirrors `net/` block for block, in files of the same names:
//!
//! | paper | burn (`net/`) | engine (`engine/`) |
//! | --- | --- | --- |
//! | 4.1 QSA | `safety.rs` | [`safety`] |
//! | 4.1 DBP | `behaviour.rs` | [`behaviour`] (the LSTM once per distinct agent of the frame) |
//! | 4.2 Priority-Aware | `priority.rs` | [`priority`] |
//! | 4.3 Leanformer | `leanformer.rs` | [`leanformer`] |
//! | 4.4 Decoder | `decoder.rs` | [`decoder`] (context projected once per target, modes batched) |
//! | shared tail, LSTM | `attention.rs`, `lstm.rs` | [`attention`], [`lstm`] |
//! | inputs | `input.rs` (`Batch`, padded) | [`input`] (`Packed`, no padding) |
//!
//! What differs is how the work is laid out, not what is computed: windows are packed by their
//! real agents (no padding rows), every matrix product covers all rows of the frame at once (all
//! targets, all agents, all nine modes), work that depends on one agent alone runs once per
//! agent, and buffers keep their size from frame to frame. [`kernels`] holds the matrix
//! products and element-wise functions, chosen at run time for the CPU.
//!
//! ```no_run
//! use cogtraj_models::engine::{Engine, Precision};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut engine = Engine::load("models/weights/cognitive".as_ref(), Precision::Int8)?;
//! # let samples: Vec<cogtraj_models::net::input::Sample> = Vec::new();
//! let mut out = vec![cogtraj_proto::TargetPrediction::default(); samples.len()];
//! let refs: Vec<&_> = samples.iter().collect();
//! let ids: Vec<u32> = samples.iter().map(|s| s.vehicles[0]).collect();
//! engine.forward(&refs, &ids, &mut out);
//! # Ok(()) }
//! ```

pub mod attention;
pub mod behaviour;
pub mod cache;
pub mod decoder;
pub mod input;
pub mod kernels;
pub mod leanformer;
pub mod linear;
pub mod lstm;
pub mod norm;
pub mod priority;
pub mod safety;
pub mod tensors;

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use cogtraj_proto::TargetPrediction;

use crate::helper::Helper;
use crate::net::NetworkConfig;
use crate::net::input::{InputScale, MAX_AGENTS};
use crate::net::window::Windows;
use crate::weights::{self, SAFETENSORS_FILE};
use behaviour::{BehaviourEncoder, BehaviourScratch};
use cache::BlockCache;
pub use cache::ProjectionCache;
use decoder::{Decoder, DecoderScratch};
use input::Packed;
pub use kernels::Isa;
use leanformer::{Leanformer, LeanformerScratch};
pub use linear::Precision;
use linear::{Work, grow};
use priority::{PriorityEncoder, PriorityScratch};
use safety::{SafetyEncoder, SafetyScratch};
pub use tensors::EngineError;

/// The blocks of the network, as [`crate::net::Cognitive`] holds them.
#[derive(Debug)]
pub struct Cognitive {
    /// QSA encoder (absent in ablation B).
    pub safety: Option<SafetyEncoder>,
    /// DBP encoder (absent in ablations A and B).
    pub behaviour: Option<BehaviourEncoder>,
    /// Priority-Aware encoder.
    pub priority: PriorityEncoder,
    /// Leanformer (its fusion is used even without the attention).
    pub interaction: Leanformer,
    /// Whether the Leanformer's attention runs (off in ablation D).
    pub interact: bool,
    /// Decoder.
    pub decoder: Decoder,
}

/// Targets a thread takes at a time when a frame runs on two threads; frames of fewer than two
/// blocks run on one thread, where waking a second one costs more than it saves. The threads
/// take the frame's blocks in turn until none is left, so a thread that the host stalls (a
/// stolen vCPU) or wakes late holds the frame up by one block at most, where an even split
/// waited for its whole half. The work is linear in the targets down to this size (packing by
/// real agents loses little sharing), so the pieces cost nothing measurable.
pub const BLOCK_TARGETS: usize = 8;

/// The cognitive network, ready to serve.
#[derive(Debug)]
pub struct Engine {
    /// The blocks.
    pub network: Cognitive,
    /// Input standardisation from the model card.
    pub scale: InputScale,
    /// The model card's name.
    pub name: String,
    precision: Precision,
    isa: Isa,
    /// One set of buffers per thread; each runs the blocks of targets its thread takes.
    lanes: Vec<Scratch>,
    /// The second thread, when there are two lanes.
    helper: Option<Helper>,
}

/// Every buffer of one forward pass, kept from frame to frame.
#[derive(Debug, Default)]
struct Scratch {
    packed: Packed,
    safety: SafetyScratch,
    behaviour: BehaviourScratch,
    priority: PriorityScratch,
    leanformer: LeanformerScratch,
    decoder: DecoderScratch,
    work: Work,
    /// QSA, DBP and priority tokens side by side, `[rows, streams * d]`.
    streams: Vec<f32>,
    stream: Vec<f32>,
    tokens: Vec<f32>,
    context: Vec<f32>,
}

impl Engine {
    /// Builds the engine from a weights directory (`model.json` for the sizes and input
    /// scale, `model.safetensors` for the tensors) computing in `precision`, on the best
    /// instruction set of this CPU.
    ///
    /// # Errors
    /// [`EngineError`] naming the file and the problem: missing, truncated or foreign files, a
    /// digest other than the model card's, a tensor missing or of the wrong shape, a card that
    /// is not the cognitive network.
    pub fn load(dir: &Path, precision: Precision) -> Result<Engine, EngineError> {
        Self::load_with(dir, precision, Isa::detect())
    }

    /// [`Engine::load`] on a given instruction set (tests compare them).
    ///
    /// # Errors
    /// As [`Engine::load`].
    pub fn load_with(dir: &Path, precision: Precision, isa: Isa) -> Result<Engine, EngineError> {
        let card_path = dir.join(weights::CARD_FILE);
        let card = weights::ModelCard::read(&card_path)?;
        let NetworkConfig::Cognitive(config) = &card.network else {
            return Err(EngineError::Unsupported {
                path: card_path,
                problem: "the engine serves the cognitive network, this card holds the LSTM baseline".into(),
            });
        };
        card.verify(dir, SAFETENSORS_FILE)?;
        let t = tensors::Tensors::read(&dir.join(SAFETENSORS_FILE), "Cognitive")?;
        let (d, heads, sw, p) = (config.d_model, config.heads, &config.switches, precision);
        let behaviour = sw.safety_module && sw.behaviour_profiling;
        let streams = 1 + usize::from(sw.safety_module) + usize::from(behaviour);
        let network = Cognitive {
            safety: sw.safety_module.then(|| SafetyEncoder::load(&t, d, heads, p)).transpose()?,
            behaviour: behaviour.then(|| BehaviourEncoder::load(&t, d, config.d_behaviour, heads, p)).transpose()?,
            priority: PriorityEncoder::load(&t, d, config.d_priority, heads, p)?,
            interaction: Leanformer::load(&t, streams, d, heads, p)?,
            interact: sw.interaction,
            decoder: Decoder::load(&t, d, config.d_decoder, config.decoder_groups, sw.multimodal, p)?,
        };
        Ok(Engine {
            network,
            scale: card.scale.clone(),
            name: card.name.clone(),
            precision,
            isa,
            lanes: vec![Scratch::default()],
            helper: None,
        })
    }

    /// Shares each frame's targets between two threads (`threads` 2: the caller's and a
    /// [`Helper`] of the engine's own), in blocks of [`BLOCK_TARGETS`] taken in turn, when
    /// there are at least two blocks; 1 keeps every frame on the caller's thread. By
    /// default, one. If the helper thread cannot be started the engine stays on one thread and
    /// says so in the log.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.set_threads(threads);
        self
    }

    /// See [`Engine::with_threads`].
    pub fn set_threads(&mut self, threads: usize) {
        self.helper = if threads >= 2 {
            Helper::new()
                .inspect_err(|error| tracing::warn!(%error, "the engine's second thread did not start; one thread"))
                .ok()
        } else {
            None
        };
        self.lanes.resize_with(if self.helper.is_some() { 2 } else { 1 }, Scratch::default);
    }

    /// Threads a large frame runs on: 1 or 2.
    pub fn threads(&self) -> usize {
        self.lanes.len()
    }

    /// The precision the engine computes in.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The instruction set the kernels run on.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Multiply-accumulates of the last [`Engine::forward`] (or [`Engine::prepare`]), counted as
    /// the layers run (matrix products, attention scores and sums, the graph convolution's
    /// adjacency product).
    pub fn macs(&self) -> u64 {
        self.lanes.iter().map(|l| l.work.macs).sum()
    }

    /// Predicts the windows `windows` (one per target, ids `ids`: `Sample`s, references to them,
    /// or a server's [`crate::net::window::SlotWindows`]), writing `out[i]` as offsets from target `i`'s current position (metres, road
    /// frame), like [`crate::net::to_predictions`] with zero positions. Every step of every
    /// window is projected; [`Engine::forward_cached`] reuses past steps' projections.
    ///
    /// # Panics
    /// If `ids` or `out` are shorter than `windows`.
    pub fn forward<W: Windows + ?Sized>(&mut self, windows: &W, ids: &[u32], out: &mut [TargetPrediction]) {
        self.run(windows, ids, out, None);
    }

    /// [`Engine::forward`] for one stream's consecutive 5 Hz steps: the input projections of
    /// past steps that `cache` holds from this stream's previous step are reused, and only the
    /// newest step of each sequence is projected (see [`cache`]). The answers are those of
    /// [`Engine::forward`], bit for bit. One cache per stream, used with one engine.
    ///
    /// # Panics
    /// If `ids` or `out` are shorter than `windows`.
    pub fn forward_cached<W: Windows + ?Sized>(
        &mut self,
        cache: &mut ProjectionCache,
        windows: &W,
        ids: &[u32],
        out: &mut [TargetPrediction],
    ) {
        self.run(windows, ids, out, Some(cache));
    }

    /// Between one 5 Hz step of a stream and the next: runs ahead the first 15 of the 16
    /// recurrent steps of the priority and DBP LSTMs for the next step's windows, for every
    /// sequence of `cache`'s last frame (the next window's first 15 steps are that frame's
    /// last 15), so that the next [`Engine::forward_cached`] runs only the newest step of each
    /// sequence that slid by one step. The answers stay bit for bit those of
    /// [`Engine::forward`]; what is not prepared (a sequence new to a window, a frame with no
    /// `prepare` before it) runs in the frame as before. Returns whether there was work: a
    /// second call finds none, nor does a cache last served by another engine. Both threads
    /// share it, taking the blocks of targets in turn. It is not interrupted: a frame that
    /// arrives meanwhile waits for it (0.8 ms at 64 targets here).
    pub fn prepare(&mut self, cache: &mut ProjectionCache) -> bool {
        let (network, isa) = (&self.network, self.isa);
        self.lanes.iter_mut().for_each(|lane| lane.work.macs = 0);
        let caches = cache.blocks();
        match (self.lanes.as_mut_slice(), &mut self.helper) {
            ([first, second], Some(helper)) if caches.iter().filter(|c| c.needs_prepare()).nth(1).is_some() => {
                let (queue, a, b) = (Mutex::new(caches.iter_mut()), AtomicBool::new(false), AtomicBool::new(false));
                let drain = |s: &mut Scratch, any: &AtomicBool| {
                    // The lock is released before the block runs.
                    while let Some(cache) = next(&queue) {
                        // Relaxed: the join orders the flags with the caller's read.
                        any.fetch_or(network.prepare(isa, cache, s), Ordering::Relaxed);
                    }
                };
                helper.join(|| drain(first, &a), || drain(second, &b));
                a.into_inner() || b.into_inner()
            }
            // Not short-circuiting: every block prepares (or counts no work).
            (lanes, _) => caches.iter_mut().fold(false, |any, cache| network.prepare(isa, cache, &mut lanes[0]) | any),
        }
    }

    fn run<W: Windows + ?Sized>(
        &mut self,
        windows: &W,
        ids: &[u32],
        out: &mut [TargetPrediction],
        cache: Option<&mut ProjectionCache>,
    ) {
        assert!(ids.len() >= windows.len() && out.len() >= windows.len(), "one id and one slot per window");
        let (network, scale, isa) = (&self.network, &self.scale, self.isa);
        let n = windows.len();
        self.lanes.iter_mut().for_each(|lane| lane.work.macs = 0);
        match (self.lanes.as_mut_slice(), &mut self.helper) {
            ([first, second], Some(helper)) if n >= 2 * BLOCK_TARGETS => {
                let blocks = n.div_ceil(BLOCK_TARGETS);
                let mut caches = cache.map(|c| {
                    let caches = c.blocks_for(blocks);
                    caches.iter_mut().for_each(|c| c.make_room(BLOCK_TARGETS * MAX_AGENTS));
                    caches.iter_mut()
                });
                // The blocks in order: (first target, its predictions, its cache).
                let queue = Mutex::new(
                    out[..n]
                        .chunks_mut(BLOCK_TARGETS)
                        .enumerate()
                        .map(move |(k, out)| (k * BLOCK_TARGETS, out, caches.as_mut().and_then(Iterator::next))),
                );
                let drain = |s: &mut Scratch| {
                    while let Some((at, out, cache)) = next(&queue) {
                        let range = at..at + out.len();
                        network.forward(isa, scale, windows, range.clone(), &ids[range], out, cache, s);
                    }
                };
                helper.join(|| drain(first), || drain(second));
            }
            (lanes, _) => {
                let cache = cache.map(|c| {
                    let cache = &mut c.blocks_for(1)[0];
                    cache.make_room(n * MAX_AGENTS);
                    cache
                });
                network.forward(isa, scale, windows, 0..n, ids, out, cache, &mut lanes[0]);
            }
        }
    }
}

/// The next block of a frame's queue, the lock released on return; a poisoned lock (a panic on
/// the other thread, which the join reports) still hands out what is left.
fn next<I: Iterator>(queue: &Mutex<I>) -> Option<I::Item> {
    queue.lock().unwrap_or_else(std::sync::PoisonError::into_inner).next()
}

impl Cognitive {
    /// [`Engine::prepare`] for one block's sequences; whether there was work (none when the
    /// block's cache needs no preparing).
    fn prepare(&self, isa: Isa, cache: &mut BlockCache, s: &mut Scratch) -> bool {
        let behaviour = self
            .behaviour
            .as_ref()
            .is_some_and(|behaviour| behaviour.prepare(isa, &mut cache.behaviour, &mut s.behaviour, &mut s.work));
        self.priority.prepare(isa, &mut cache.priority, &mut s.priority, &mut s.work) || behaviour
    }

    /// The forward pass of one block of a frame (or all of it): the windows `range` of `windows`,
    /// its multiply-accumulates added to those `s` counted so far in the frame.
    #[allow(clippy::too_many_arguments)]
    fn forward<W: Windows + ?Sized>(
        &self,
        isa: Isa,
        scale: &InputScale,
        windows: &W,
        range: std::ops::Range<usize>,
        ids: &[u32],
        out: &mut [TargetPrediction],
        mut cache: Option<&mut BlockCache>,
        s: &mut Scratch,
    ) {
        if range.is_empty() {
            if let Some(cache) = cache {
                cache.idle();
            }
            return;
        }
        s.packed.fill(windows, range, scale);
        let input = &s.packed;
        let (rows, b, d) = (input.rows, input.windows, self.interaction.fuse.n);
        let streams = self.interaction.fuse.k / d;
        grow(&mut s.streams, rows * streams * d);
        grow(&mut s.stream, rows * d);
        grow(&mut s.tokens, rows * d);
        grow(&mut s.context, b * d);
        // Streams in the order of the fusion: DBP, QSA, priority.
        let mut column = 0;
        let place = |streams_buf: &mut [f32], token: &[f32], column: &mut usize| {
            for r in 0..rows {
                let at = (r * streams + *column) * d;
                streams_buf[at..at + d].copy_from_slice(&token[r * d..(r + 1) * d]);
            }
            *column += 1;
        };
        if let Some(safety) = &self.safety {
            let q = &mut s.tokens[..rows * d];
            safety.forward(isa, input, q, &mut s.safety, &mut s.work);
            if let Some(behaviour) = &self.behaviour {
                let token = &mut s.stream[..rows * d];
                let cache = cache.as_deref_mut().map(|c| &mut c.behaviour);
                behaviour.forward(isa, input, q, token, cache, &mut s.behaviour, &mut s.work);
                place(&mut s.streams, token, &mut column);
            }
            place(&mut s.streams, q, &mut column);
        }
        let token = &mut s.stream[..rows * d];
        let cache = cache.map(|c| &mut c.priority);
        self.priority.forward(isa, input, token, cache, &mut s.priority, &mut s.work);
        place(&mut s.streams, token, &mut column);
        let tokens = &mut s.tokens[..rows * d];
        self.interaction.fuse(isa, &s.streams[..rows * streams * d], tokens, &mut s.work);
        let context = &mut s.context[..b * d];
        self.interaction.forward(isa, input, tokens, self.interact, context, &mut s.leanformer, &mut s.work);
        self.decoder.forward(isa, context, &input.velocity[..b * 2], ids, out, &mut s.decoder, &mut s.work);
    }
}
