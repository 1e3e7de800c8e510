//! Input projections of past steps, kept across frames (`MODEL.md`, "Serving-aware
//! structure"): a recurrent encoder's input at a past step never changes, so when a 5 Hz step
//! slides a window by one step, fifteen of its sixteen projections `x_t W_x + b` are the ones
//! the previous step computed, and only the newest step is projected.
//!
//! Each cached sequence (a target-agent pair of the priority encoder, a distinct agent of the
//! DBP encoder) keeps a ring of its last [`HISTORY`] inputs and their projections under a key.
//! A projection is reused only when its input is bit for bit the one it was computed from: the
//! new window's steps `0..15` must equal the stored steps `1..16` (a one-step slide) or all of
//! them (the same step again); anything else (a gap, a reset stream, an agent seen anew) projects
//! the whole sequence. So the answers are exactly those of an engine without the cache, which
//! the tests check, and no bookkeeping of time is needed. The sequences a frame does not meet
//! are dropped when it starts, their slots handed to the ones it meets anew; buffers keep their
//! size, so a warm cache allocates nothing. A sequence costs about 9 KB (16 inputs and their
//! projections, f32): about 5 MB per stream at 64 targets of 100 agents.

use std::collections::HashMap;
use std::collections::hash_map::Entry;

use super::kernels::Isa;
use super::linear::{Linear, Work, grow};
use crate::data::windows::HISTORY;

/// No slot yet.
const NONE: u32 = u32::MAX;

/// The projection caches of one stream: one per encoder and per engine thread (a thread's
/// share of the targets is stable from step to step while the targets are).
#[derive(Debug, Default)]
pub struct ProjectionCache {
    pub(crate) lanes: Vec<LaneCache>,
}

/// The caches one engine thread uses.
#[derive(Debug, Default)]
pub(crate) struct LaneCache {
    /// Priority LSTM, keyed by target and agent vehicle ids.
    pub(crate) priority: StepCache,
    /// DBP LSTM, keyed by vehicle id.
    pub(crate) behaviour: StepCache,
}

impl LaneCache {
    /// Records a frame in which this thread ran nothing: nothing projected, nothing reused.
    /// Its rings stay; the bit-for-bit check decides later whether they still serve.
    pub(crate) fn idle(&mut self) {
        for c in [&mut self.priority, &mut self.behaviour] {
            (c.projected, c.reused) = (0, 0);
        }
    }
}

impl ProjectionCache {
    /// An empty cache; it fills on the first frame it serves.
    pub fn new() -> ProjectionCache {
        ProjectionCache::default()
    }

    /// Sequence-steps projected in the last frame, per encoder: `(priority, behaviour)`, summed
    /// over the threads (what [`crate::net::CognitiveConfig::frame_macs`] counts).
    pub fn projected(&self) -> (usize, usize) {
        self.lanes.iter().fold((0, 0), |(p, b), l| (p + l.priority.projected, b + l.behaviour.projected))
    }

    /// Sequence-steps whose projection was reused in the last frame, `(priority, behaviour)`.
    pub fn reused(&self) -> (usize, usize) {
        self.lanes.iter().fold((0, 0), |(p, b), l| (p + l.priority.reused, b + l.behaviour.reused))
    }

    pub(crate) fn lanes(&mut self, n: usize) -> &mut [LaneCache] {
        if self.lanes.len() < n {
            self.lanes.resize_with(n, LaneCache::default);
        }
        &mut self.lanes[..n]
    }
}

/// Rings of inputs and projections for one linear layer, one ring per key.
#[derive(Debug, Default)]
pub(crate) struct StepCache {
    /// The layer the projections come from (its weights' address), inputs and outputs.
    layer: (usize, usize, usize),
    slots: HashMap<u64, u32>,
    /// `[slots, HISTORY, k]`: the ring of inputs of each slot.
    inputs: Vec<f32>,
    /// `[slots, HISTORY, n]`: their projections.
    outputs: Vec<f32>,
    /// Ring position of each slot's oldest step.
    base: Vec<u8>,
    /// The frame that last used each slot.
    used: Vec<u64>,
    /// Slots to hand out again.
    free: Vec<u32>,
    /// Slots handed out this frame for a key met twice; freed at the next.
    unnamed: Vec<u32>,
    frame: u64,
    /// The slot of each row of the current frame, and whether it held the row's sequence in
    /// the previous frame.
    slot_of_row: Vec<(u32, bool)>,
    /// `(slot, ring position)` of each step to project this frame.
    todo: Vec<(u32, u8)>,
    todo_inputs: Vec<f32>,
    todo_outputs: Vec<f32>,
    /// Sequence-steps projected and reused in the current frame.
    pub(crate) projected: usize,
    pub(crate) reused: usize,
}

/// The projected inputs of a frame's sequences, read through their rings.
pub struct Rings<'a> {
    outputs: &'a [f32],
    base: &'a [u8],
    slot_of_row: &'a [(u32, bool)],
    n: usize,
}

impl Rings<'_> {
    /// The projection of row `row` at step `t` (`0` the oldest), `[n]`.
    #[inline]
    pub fn at(&self, row: usize, t: usize) -> &[f32] {
        let slot = self.slot_of_row[row].0 as usize;
        let position = (self.base[slot] as usize + t) % HISTORY;
        let at = (slot * HISTORY + position) * self.n;
        &self.outputs[at..at + self.n]
    }
}

impl StepCache {
    /// Projects the inputs `x` (time-major `[HISTORY, rows, k]`) of the frame's sequences
    /// (`key(row)` naming each) through `layer`, reusing what earlier frames projected, and
    /// returns the projections by row and step.
    pub(crate) fn project(
        &mut self,
        isa: Isa,
        layer: &Linear,
        x: &[f32],
        rows: usize,
        key: impl Fn(usize) -> u64,
        q: &mut Work,
    ) -> Rings<'_> {
        let (k, n) = (layer.k, layer.n);
        let identity = (layer.weight.as_ptr() as usize, k, n);
        if self.layer != identity {
            *self = StepCache { layer: identity, ..StepCache::default() };
        }
        self.frame += 1;
        (self.projected, self.reused) = (0, 0);
        self.todo.clear();
        self.claim_slots(rows, &key);
        for row in 0..rows {
            let (slot, seen) = self.slot_of_row[row];
            let s = slot as usize;
            let (base, ring) = (self.base[s] as usize, &self.inputs[s * HISTORY * k..(s + 1) * HISTORY * k]);
            // Whether stored steps `shift..` are the new steps `..HISTORY - shift`, bit for bit.
            let holds = |shift: usize| {
                (0..HISTORY - shift).all(|t| {
                    let at = ((base + shift + t) % HISTORY) * k;
                    let new = &x[(t * rows + row) * k..(t * rows + row + 1) * k];
                    ring[at..at + k].iter().zip(new).all(|(a, b)| a.to_bits() == b.to_bits())
                })
            };
            // The same step again, a one-step slide, or nothing to reuse.
            let (keep, base) = if seen && holds(0) {
                (HISTORY, base)
            } else if seen && holds(1) {
                (HISTORY - 1, (base + 1) % HISTORY)
            } else {
                (0, 0)
            };
            self.base[s] = base as u8;
            self.reused += keep;
            for t in keep..HISTORY {
                let position = (base + t) % HISTORY;
                let at = (s * HISTORY + position) * k;
                self.inputs[at..at + k].copy_from_slice(&x[(t * rows + row) * k..(t * rows + row + 1) * k]);
                self.todo.push((slot, position as u8));
            }
        }
        // Every step without a projection, in products of at most `rows` rows (so the buffers
        // grow only with the largest frame, however many sequences are new).
        self.projected = self.todo.len();
        let chunk = rows.max(1);
        grow(&mut self.todo_inputs, chunk * k);
        grow(&mut self.todo_outputs, chunk * n);
        for todo in self.todo.chunks(chunk) {
            let m = todo.len();
            for (i, &(slot, position)) in todo.iter().enumerate() {
                let at = (slot as usize * HISTORY + position as usize) * k;
                self.todo_inputs[i * k..(i + 1) * k].copy_from_slice(&self.inputs[at..at + k]);
            }
            layer.forward(isa, &self.todo_inputs[..m * k], &mut self.todo_outputs[..m * n], q);
            for (i, &(slot, position)) in todo.iter().enumerate() {
                let at = (slot as usize * HISTORY + position as usize) * n;
                self.outputs[at..at + n].copy_from_slice(&self.todo_outputs[i * n..(i + 1) * n]);
            }
        }
        Rings { outputs: &self.outputs, base: &self.base, slot_of_row: &self.slot_of_row, n }
    }

    /// Gives each row its slot and whether that slot held the row's sequence in the previous
    /// frame. Keys the frame does not meet are freed first, so the slots in use never exceed
    /// the frame's rows (and the buffers stop growing once the largest frame has been seen). A
    /// key met twice in one frame (two sequences of one vehicle that differ) gets a slot of its
    /// own that no key names, freed at the next frame.
    fn claim_slots(&mut self, rows: usize, key: &impl Fn(usize) -> u64) {
        let frame = self.frame;
        for slot in self.unnamed.drain(..) {
            self.used[slot as usize] = 0;
            self.free.push(slot);
        }
        // Room for the frame's keys (and for deletions to be rehashed in place), its steps and
        // its repeated keys: these grow only with the largest frame.
        if self.slots.capacity() < 2 * rows {
            self.slots.reserve(2 * rows - self.slots.len());
        }
        self.todo.reserve(rows * HISTORY);
        self.unnamed.reserve(rows);
        self.slot_of_row.clear();
        for row in 0..rows {
            let found = self.slots.get(&key(row)).copied().filter(|&s| self.used[s as usize] != frame);
            let entry = match found {
                Some(slot) => {
                    let seen = self.used[slot as usize] + 1 == frame;
                    self.used[slot as usize] = frame;
                    (slot, seen)
                }
                None => (NONE, false),
            };
            self.slot_of_row.push(entry);
        }
        let (used, free) = (&self.used, &mut self.free);
        self.slots.retain(|_, &mut slot| {
            let met = used[slot as usize] == frame;
            if !met {
                free.push(slot);
            }
            met
        });
        for row in 0..rows {
            if self.slot_of_row[row].0 != NONE {
                continue;
            }
            let slot = self.new_slot();
            self.used[slot as usize] = frame;
            match self.slots.entry(key(row)) {
                Entry::Vacant(entry) => {
                    entry.insert(slot);
                }
                Entry::Occupied(_) => self.unnamed.push(slot),
            }
            self.slot_of_row[row] = (slot, false);
        }
    }

    fn new_slot(&mut self) -> u32 {
        if let Some(slot) = self.free.pop() {
            return slot;
        }
        let slot = self.base.len();
        self.base.push(0);
        self.used.push(0);
        // Every slot may be free at once.
        self.free.reserve(self.base.len());
        grow(&mut self.inputs, (slot + 1) * HISTORY * self.layer.1);
        grow(&mut self.outputs, (slot + 1) * HISTORY * self.layer.2);
        slot as u32
    }
}
