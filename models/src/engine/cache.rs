//! Input projections of past steps, kept across frames (`MODEL.md`, "Serving-aware
//! structure"): a recurrent encoder's input at a past step never changes, so when a 5 Hz step
//! slides a window by one step, fifteen of its sixteen projections `x_t W_x + b` are the ones
//! the previous step computed, and only the newest step is projected.
//!
//! Each cached sequence (a target-agent pair of the priority encoder, a distinct agent of a
//! block of targets for the DBP encoder) keeps a ring of its last [`HISTORY`] inputs and their
//! projections under a key. A projection is reused only when its input is bit for bit the one it
//! was computed from: the new window's steps `0..15` must equal the stored steps `1..16` (a
//! one-step slide) or all of them (the same step again); anything else (a gap, a reset stream,
//! an agent seen anew) projects the whole sequence. So the answers are exactly those of an engine without the cache, which
//! the tests check, and no bookkeeping of time is needed. The sequences a frame does not meet
//! are dropped when it starts, their slots handed to the ones it meets anew; buffers keep their
//! size, so a warm cache allocates nothing. A sequence costs about 9 KB (16 inputs and their
//! projections, f32): about 5 MB per stream at 64 targets of 100 agents. Each block of targets
//! reserves room at once for the most sequences its targets can have (8 targets of up to 13
//! agents: about 1.4 MB of address space, of which only what sequences use is touched), so that
//! its buffers do not grow each time a frame brings it more agents than before.
//!
//! The cache also holds each sequence's recurrent state run ahead: once a frame is answered,
//! the next step's window starts with this frame's steps `1..16`, so [`super::Engine::prepare`]
//! can run the recurrence over those fifteen steps between frames and keep its hidden and cell
//! state (`[h, c]` per slot, tagged with the ring position it starts at). At the next step a
//! sequence whose stored steps slid by one resumes from that state and runs its newest step
//! only; a sequence without one runs its first fifteen steps in the frame, as before. The state
//! is the one the frame would have computed, from the same inputs by the same kernels row by
//! row, so the answers stay bit for bit those without the cache.

use std::collections::HashMap;
use std::collections::hash_map::Entry;

use super::kernels::Isa;
use super::kernels::math::StepInput;
use super::linear::{Linear, Work, grow};
use crate::data::windows::HISTORY;

/// No slot yet.
const NONE: u32 = u32::MAX;

/// No recurrent state stored for a slot.
const NO_STATE: u8 = u8::MAX;

/// The projection caches of one stream: one per encoder and per block of targets (the targets
/// of a block are stable from step to step while the frame's targets are, whichever thread
/// runs it).
#[derive(Debug, Default)]
pub struct ProjectionCache {
    pub(crate) blocks: Vec<BlockCache>,
}

/// The caches of one block of targets.
#[derive(Debug, Default)]
pub(crate) struct BlockCache {
    /// Priority LSTM, keyed by target and agent vehicle ids.
    pub(crate) priority: StepCache,
    /// DBP LSTM, keyed by vehicle id.
    pub(crate) behaviour: StepCache,
}

impl BlockCache {
    /// Makes room for frames of up to `rows` sequences per encoder (a block's targets times the
    /// agents a window may hold), so that a warm cache allocates nothing whatever its frames
    /// hold; the buffers are sized at the next frame.
    pub(crate) fn make_room(&mut self, rows: usize) {
        for c in [&mut self.priority, &mut self.behaviour] {
            c.room = c.room.max(rows);
        }
    }

    /// Whether [`super::Engine::prepare`] has work here: a frame served and not yet prepared.
    pub(crate) fn needs_prepare(&self) -> bool {
        self.priority.needs_prepare() || self.behaviour.needs_prepare()
    }

    /// Records a frame in which this thread ran nothing: nothing projected, nothing reused, no
    /// rows (so nothing to prepare). Its rings stay; the bit-for-bit check decides later whether
    /// they still serve.
    pub(crate) fn idle(&mut self) {
        for c in [&mut self.priority, &mut self.behaviour] {
            (c.projected, c.reused, c.resumed) = (0, 0, 0);
            c.slot_of_row.clear();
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
        self.blocks.iter().fold((0, 0), |(p, b), l| (p + l.priority.projected, b + l.behaviour.projected))
    }

    /// Sequence-steps whose projection was reused in the last frame, `(priority, behaviour)`.
    pub fn reused(&self) -> (usize, usize) {
        self.blocks.iter().fold((0, 0), |(p, b), l| (p + l.priority.reused, b + l.behaviour.reused))
    }

    /// Sequences of the last frame that resumed from a state run ahead by
    /// [`super::Engine::prepare`] and so ran their newest step only, `(priority, behaviour)`.
    pub fn resumed(&self) -> (usize, usize) {
        self.blocks.iter().fold((0, 0), |(p, b), l| (p + l.priority.resumed, b + l.behaviour.resumed))
    }

    /// The caches of a frame's `n` blocks of targets ([`super::BLOCK_TARGETS`] each, or one
    /// block for a frame on one thread), made on first use; those of the blocks a larger frame
    /// had beyond them are marked idle.
    pub(crate) fn blocks_for(&mut self, n: usize) -> &mut [BlockCache] {
        if self.blocks.len() < n {
            self.blocks.resize_with(n, BlockCache::default);
        }
        self.blocks[n..].iter_mut().for_each(BlockCache::idle);
        &mut self.blocks[..n]
    }

    /// The caches of every block the stream has had.
    pub(crate) fn blocks(&mut self) -> &mut [BlockCache] {
        &mut self.blocks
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
    /// `[slots, 2h]` (`h = n / 4`): the hidden and cell state of each slot's recurrence after
    /// the first `HISTORY - 1` steps of the window starting at ring position `state_at[slot]`.
    state: Vec<f32>,
    /// Where each slot's `state` starts, or [`NO_STATE`].
    state_at: Vec<u8>,
    /// Whether `state` was run ahead for the slots of the current frame.
    prepared: bool,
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
    /// The slots of the frame's rows whose state must be run in the frame.
    without_state: Vec<(u32, bool)>,
    /// `(slot, ring position)` of each step to project this frame.
    todo: Vec<(u32, u8)>,
    todo_inputs: Vec<f32>,
    todo_outputs: Vec<f32>,
    /// Sequence-steps projected and reused in the current frame, and its sequences that
    /// resumed from a state run ahead.
    pub(crate) projected: usize,
    pub(crate) reused: usize,
    pub(crate) resumed: usize,
    /// The most rows a frame of this cache may have ([`BlockCache::make_room`]): the buffers
    /// are sized for them at once, rather than growing each time a frame has more rows than
    /// any before.
    room: usize,
}

/// The projected inputs of a frame's sequences, read through their rings.
pub struct Rings<'a> {
    outputs: &'a [f32],
    base: &'a [u8],
    slot_of_row: &'a [(u32, bool)],
    n: usize,
    /// Steps from each ring's oldest to the rows' step 0: 0 for the frame's windows, 1 for the
    /// next step's (run ahead).
    offset: usize,
}

impl Rings<'_> {
    /// The rows.
    pub(crate) fn len(&self) -> usize {
        self.slot_of_row.len()
    }

    /// The projection of row `row` at step `t` (`0` the oldest), `[n]`.
    #[inline]
    pub fn at(&self, row: usize, t: usize) -> &[f32] {
        let slot = self.slot_of_row[row].0 as usize;
        let position = (self.base[slot] as usize + self.offset + t) % HISTORY;
        let at = (slot * HISTORY + position) * self.n;
        &self.outputs[at..at + self.n]
    }

    /// The rows from `first` on at step `t`, as an LSTM cell's input (its row 0 is row `first`).
    pub(crate) fn step(&self, t: usize, first: usize) -> RingStep<'_> {
        RingStep { rings: self, t, first }
    }
}

/// The projections of a [`Rings`]' rows at one step: what an LSTM cell adds to each row's gates.
pub(crate) struct RingStep<'a> {
    rings: &'a Rings<'a>,
    t: usize,
    /// The rings' row that is the input's row 0.
    first: usize,
}

impl StepInput for RingStep<'_> {
    #[inline(always)]
    fn row(&self, r: usize, width: usize) -> Option<&[f32]> {
        debug_assert_eq!(width, self.rings.n, "a ring row is one projection");
        Some(self.rings.at(self.first + r, self.t))
    }
}

impl StepCache {
    /// Projects the inputs `x` (time-major `[HISTORY, rows, k]`) of the frame's sequences
    /// (`key(row)` naming each) through `layer`, reusing what earlier frames projected; then
    /// [`StepCache::rings`] reads the projections by row and step.
    pub(crate) fn project(
        &mut self,
        isa: Isa,
        layer: &Linear,
        x: &[f32],
        rows: usize,
        key: impl Fn(usize) -> u64,
        q: &mut Work,
    ) {
        let (k, n) = (layer.k, layer.n);
        let identity = identity_of(layer);
        if self.layer != identity {
            *self = StepCache { layer: identity, room: self.room, ..StepCache::default() };
        }
        self.frame += 1;
        (self.projected, self.reused, self.resumed, self.prepared) = (0, 0, 0, false);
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
            if keep == 0 {
                self.state_at[s] = NO_STATE;
            }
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
        grow(&mut self.todo_inputs, chunk.max(self.room) * k);
        grow(&mut self.todo_outputs, chunk.max(self.room) * n);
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
    }

    /// The current frame's projections by row and step (after [`StepCache::project`]).
    pub(crate) fn rings(&self) -> Rings<'_> {
        self.rings_of(&self.slot_of_row, 0)
    }

    /// The projections of the sequences in slots `rows`, their step 0 `offset` steps after
    /// each ring's oldest.
    fn rings_of<'a>(&'a self, rows: &'a [(u32, bool)], offset: usize) -> Rings<'a> {
        Rings { outputs: &self.outputs, base: &self.base, slot_of_row: rows, n: self.layer.2, offset }
    }

    /// Collects the frame's rows whose first `HISTORY - 1` steps no [`StepCache::prepare`] ran
    /// and returns their projections by row (of that collection) and step; the frame's other
    /// rows resume from their stored state.
    pub(crate) fn rows_without_state(&mut self) -> Rings<'_> {
        self.without_state.clear();
        self.without_state.reserve(self.slot_of_row.len());
        let (state_at, base) = (&self.state_at, &self.base);
        let missing = self.slot_of_row.iter().filter(|&&(slot, _)| state_at[slot as usize] != base[slot as usize]);
        self.without_state.extend(missing);
        self.resumed = self.slot_of_row.len() - self.without_state.len();
        self.rings_of(&self.without_state, 0)
    }

    /// Stores the state `[hidden, cell]` (each `[rows, h]`) reached by the rows of
    /// [`StepCache::rows_without_state`] after `HISTORY - 1` steps.
    pub(crate) fn store_states_without(&mut self, hidden: &[f32], cell: &[f32]) {
        let h = self.hidden_size();
        store_states(&mut self.state, &mut self.state_at, &self.base, &self.without_state, 0, h, hidden, cell);
    }

    /// The recurrence's hidden size `h`: the projections are its `4h` gates.
    fn hidden_size(&self) -> usize {
        self.layer.2 / 4
    }

    /// The projections of the next step's window of every row of the current frame (its steps
    /// `1..HISTORY`), by row and step, to run ahead; `None` when there is nothing to run (no
    /// frame, this one already prepared, or a cache filled through another layer than `layer`).
    pub(crate) fn prepare(&mut self, layer: &Linear) -> Option<Rings<'_>> {
        if !self.needs_prepare() || self.layer != identity_of(layer) {
            return None;
        }
        self.prepared = true;
        Some(self.rings_of(&self.slot_of_row, 1))
    }

    /// Whether a frame was served and not yet prepared.
    fn needs_prepare(&self) -> bool {
        !self.prepared && !self.slot_of_row.is_empty()
    }

    /// Stores the state `[hidden, cell]` reached by every row of [`StepCache::prepare`].
    pub(crate) fn store_prepared(&mut self, hidden: &[f32], cell: &[f32]) {
        let h = self.hidden_size();
        store_states(&mut self.state, &mut self.state_at, &self.base, &self.slot_of_row, 1, h, hidden, cell);
    }

    /// Copies each of the frame's rows' stored state into `hidden` and `cell` (`[rows, h]`).
    pub(crate) fn load_states(&self, hidden: &mut [f32], cell: &mut [f32]) {
        let h = self.hidden_size();
        let rows = hidden.chunks_exact_mut(h).zip(cell.chunks_exact_mut(h));
        for (&(slot, _), (hidden, cell)) in self.slot_of_row.iter().zip(rows) {
            let state = &self.state[slot as usize * 2 * h..(slot as usize + 1) * 2 * h];
            hidden.copy_from_slice(&state[..h]);
            cell.copy_from_slice(&state[h..]);
        }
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
        // Room for the frame's keys (and for deletions to be rehashed in place), its steps, its
        // repeated keys and its slots (never more than its rows): these grow only with the
        // largest frame, or not at all within the room made.
        let room = rows.max(self.room);
        if self.slots.capacity() < 2 * room {
            self.slots.reserve(2 * room - self.slots.len());
        }
        let (k, n) = (self.layer.1, self.layer.2);
        for (buffer, per_slot) in
            [(&mut self.inputs, HISTORY * k), (&mut self.outputs, HISTORY * n), (&mut self.state, n / 2)]
        {
            capacity(buffer, room * per_slot);
        }
        capacity(&mut self.base, room);
        capacity(&mut self.state_at, room);
        capacity(&mut self.used, room);
        capacity(&mut self.free, room);
        capacity(&mut self.unnamed, room);
        capacity(&mut self.slot_of_row, room);
        capacity(&mut self.without_state, room);
        capacity(&mut self.todo, room * HISTORY);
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
        self.state_at.push(NO_STATE);
        self.used.push(0);
        // Every slot may be free at once.
        self.free.reserve(self.base.len());
        grow(&mut self.inputs, (slot + 1) * HISTORY * self.layer.1);
        grow(&mut self.outputs, (slot + 1) * HISTORY * self.layer.2);
        grow(&mut self.state, (slot + 1) * self.layer.2 / 2);
        slot as u32
    }
}

/// Makes `v`'s capacity at least `len` (where `Vec::reserve` counts from its length).
fn capacity<T>(v: &mut Vec<T>, len: usize) {
    v.reserve(len.saturating_sub(v.len()));
}

/// What identifies the layer a cache's projections come from: its weights' address, inputs and
/// outputs.
fn identity_of(layer: &Linear) -> (usize, usize, usize) {
    (layer.weight.as_ptr() as usize, layer.k, layer.n)
}

/// Writes row `i`'s `hidden` and `cell` (`[rows, h]`) as the state of slot `slots[i]`, starting
/// `offset` steps after that slot's oldest.
#[allow(clippy::too_many_arguments)]
fn store_states(
    state: &mut [f32],
    state_at: &mut [u8],
    base: &[u8],
    slots: &[(u32, bool)],
    offset: usize,
    h: usize,
    hidden: &[f32],
    cell: &[f32],
) {
    for (i, &(slot, _)) in slots.iter().enumerate() {
        let s = slot as usize;
        state[s * 2 * h..s * 2 * h + h].copy_from_slice(&hidden[i * h..(i + 1) * h]);
        state[s * 2 * h + h..(s + 1) * 2 * h].copy_from_slice(&cell[i * h..(i + 1) * h]);
        state_at[s] = ((base[s] as usize + offset) % HISTORY) as u8;
    }
}
