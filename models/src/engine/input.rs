//! What the engine reads: the windows of one frame packed by their real agents (no padding),
//! standardised exactly as [`crate::net::input::Batch`] does, with the agents that several
//! windows share listed once.
//!
//! Rows: window `i` owns rows `offsets[i] .. offsets[i + 1]`, its target first. Sequences are
//! time-major (`[T, rows, features]`), so each recurrent step reads one contiguous block.

use std::collections::HashMap;
use std::ops::Range;

use super::linear::grow;
use crate::data::windows::HISTORY;
use crate::features::behaviour::BEHAVIOUR_FEATURES;
use crate::features::safety::PAIR_FEATURES;
use crate::net::input::{InputScale, PRIORITY_INPUTS, Standardiser, write_adjacency};
use crate::net::window::{WindowInput, Windows};

/// No further unique agent with the same vehicle id.
const END: u32 = u32::MAX;

/// One frame's windows, packed. Buffers keep their capacity from frame to frame.
#[derive(Debug, Default)]
pub struct Packed {
    /// Windows (targets) in the frame.
    pub windows: usize,
    /// Rows: agents summed over the windows.
    pub rows: usize,
    /// Row ranges per window, `[windows + 1]`.
    pub offsets: Vec<usize>,
    /// Standardised QSA values, `[rows, 16 * 5]` (zero for targets and absent steps).
    pub safety: Vec<f32>,
    /// Standardised priority inputs, time-major `[16, rows, 12]`.
    pub priority: Vec<f32>,
    /// Distinct agents (by vehicle id and identical behaviour inputs).
    pub unique: usize,
    /// The distinct agent of each row, `[rows]`.
    pub unique_of_row: Vec<u32>,
    /// Standardised behaviour indices of the distinct agents, time-major `[16, unique, 18]`.
    pub behaviour: Vec<f32>,
    /// Normalised adjacency of each window, `[agents_i, agents_i]` one after the other; window
    /// `i` starts at `adjacency_offsets[i]`.
    pub adjacency: Vec<f32>,
    /// Where each window's adjacency starts, `[windows + 1]`.
    pub adjacency_offsets: Vec<usize>,
    /// Each target's current velocity, m/s, `[windows, 2]`.
    pub velocity: Vec<f32>,
    /// The window of each row, `[rows]`.
    pub window_of: Vec<u32>,
    /// The vehicle id of each row, `[rows]` (a window's first row is its target).
    pub vehicle_of_row: Vec<u32>,
    /// The vehicle id of each distinct agent, `[unique]`.
    pub vehicle_of_unique: Vec<u32>,
    first_of_vehicle: HashMap<u32, u32>,
    next_same_vehicle: Vec<u32>,
    /// Per distinct agent: its standardised behaviour inputs, `[unique, 16 * 18]`, agent-major
    /// (compared when a vehicle id repeats; copied time-major into `behaviour`).
    behaviour_rows: Vec<f32>,
}

/// Whether `a` and `b` hold the same numbers bit for bit (the same inputs give the same
/// outputs), compared 8 at a time so that it vectorises.
fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len()
        && a.chunks(8)
            .zip(b.chunks(8))
            .all(|(x, y)| x.iter().zip(y).fold(0, |d, (p, q)| d | (p.to_bits() ^ q.to_bits())) == 0)
}

impl Packed {
    /// Packs the windows `range` of `windows` with `scale`, reusing the buffers.
    pub fn fill<W: Windows + ?Sized>(&mut self, windows: &W, range: Range<usize>, scale: &InputScale) {
        let rows: usize = range.clone().map(|i| windows.window(i).agents()).sum();
        let (b, t) = (range.len(), HISTORY);
        self.windows = b;
        self.rows = rows;
        self.offsets.clear();
        self.adjacency_offsets.clear();
        grow(&mut self.safety, rows * t * PAIR_FEATURES);
        grow(&mut self.priority, t * rows * PRIORITY_INPUTS);
        grow(&mut self.unique_of_row, rows);
        grow(&mut self.behaviour_rows, rows * t * BEHAVIOUR_FEATURES);
        grow(&mut self.velocity, b * 2);
        grow(&mut self.window_of, rows);
        self.safety[..rows * t * PAIR_FEATURES].fill(0.0);
        self.priority[..t * rows * PRIORITY_INPUTS].fill(0.0);
        grow(&mut self.vehicle_of_row, rows);
        self.first_of_vehicle.clear();
        self.next_same_vehicle.clear();
        self.vehicle_of_unique.clear();
        self.unique = 0;
        let adjacency_len: usize = range.clone().map(|i| windows.window(i).agents().pow(2)).sum();
        grow(&mut self.adjacency, adjacency_len);
        let (mut row, mut adjacency_at) = (0, 0);
        let standardiser = scale.standardiser();
        for (i, s) in range.map(|i| windows.window(i)).enumerate() {
            self.offsets.push(row);
            self.adjacency_offsets.push(adjacency_at);
            let a = s.agents();
            let adjacency = &mut self.adjacency[adjacency_at..adjacency_at + a * a];
            adjacency.fill(0.0);
            write_adjacency(&s, adjacency, a);
            adjacency_at += a * a;
            self.velocity[i * 2..i * 2 + 2].copy_from_slice(&s.velocity());
            for agent in 0..a {
                self.window_of[row] = i as u32;
                self.pack_row(&s, agent, row, &standardiser);
                row += 1;
            }
        }
        self.offsets.push(row);
        self.adjacency_offsets.push(adjacency_at);
        let u = self.unique;
        grow(&mut self.behaviour, t * u * BEHAVIOUR_FEATURES);
        for k in 0..t {
            for j in 0..u {
                let from = (j * t + k) * BEHAVIOUR_FEATURES;
                let to = (k * u + j) * BEHAVIOUR_FEATURES;
                self.behaviour[to..to + BEHAVIOUR_FEATURES]
                    .copy_from_slice(&self.behaviour_rows[from..from + BEHAVIOUR_FEATURES]);
            }
        }
    }

    fn pack_row<S: WindowInput>(&mut self, s: &S, agent: usize, row: usize, scale: &Standardiser) {
        let (t, rows) = (HISTORY, self.rows);
        // The candidate distinct agent's behaviour inputs, written at the next free slot.
        let u = self.unique;
        let candidate = u * t * BEHAVIOUR_FEATURES;
        self.behaviour_rows[candidate..candidate + t * BEHAVIOUR_FEATURES].fill(0.0);
        for k in 0..t {
            let (safety, priority) = ((row * t + k) * PAIR_FEATURES, (k * rows + row) * PRIORITY_INPUTS);
            let behaviour = candidate + k * BEHAVIOUR_FEATURES;
            scale.step(
                s,
                agent,
                k,
                &mut self.safety[safety..safety + PAIR_FEATURES],
                &mut self.behaviour_rows[behaviour..behaviour + BEHAVIOUR_FEATURES],
                &mut self.priority[priority..priority + PRIORITY_INPUTS],
            );
        }
        let vehicle = s.vehicle(agent);
        self.vehicle_of_row[row] = vehicle;
        let len = t * BEHAVIOUR_FEATURES;
        let mut previous = END;
        let mut at = self.first_of_vehicle.get(&vehicle).copied().unwrap_or(END);
        while at != END {
            let known = at as usize * len;
            if same_bits(&self.behaviour_rows[known..known + len], &self.behaviour_rows[candidate..candidate + len]) {
                self.unique_of_row[row] = at;
                return;
            }
            previous = at;
            at = self.next_same_vehicle[at as usize];
        }
        // A new distinct agent: keep the candidate.
        if previous == END {
            self.first_of_vehicle.insert(vehicle, u as u32);
        } else {
            self.next_same_vehicle[previous as usize] = u as u32;
        }
        self.next_same_vehicle.push(END);
        self.vehicle_of_unique.push(vehicle);
        self.unique_of_row[row] = u as u32;
        self.unique += 1;
    }

    /// The rows of window `i`.
    pub fn window(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i]..self.offsets[i + 1]
    }

    /// The cache key of row `r`'s pair: its window's target and its own vehicle id.
    pub fn pair_key(&self, r: usize) -> u64 {
        let target = self.vehicle_of_row[self.offsets[self.window_of[r] as usize]];
        (u64::from(target) << 32) | u64::from(self.vehicle_of_row[r])
    }

    /// The rows of the window that holds row `r`.
    pub fn window_of_row(&self, r: usize) -> std::ops::Range<usize> {
        self.window(self.window_of[r] as usize)
    }
}
