//! [`PairMemory`]: one target's per-step safety values against each of its neighbours, kept from
//! one 5 Hz step to the next.
//!
//! A step's inverse TTC, SPR and DRV depend on that step's two states alone
//! ([`pair_step`]), and a past step's states never change. So the window of the next step needs
//! only its newest step computed per pair, 1 of the 16; TET and TIT, sums over the window,
//! are then redone from the kept values ([`super::safety::with_exposure`]). The numbers are the
//! ones [`super::safety::pair_steps`] computes from scratch, bit for bit.

use super::AgentSteps;
use super::safety::{STEP_PAIR_VALUES, pair_step};
use crate::data::windows::HISTORY;

/// Per-step values of a pair over a window, oldest first: `[inverse TTC, SPR, DRV]` per step.
pub type PairSteps = [[f32; STEP_PAIR_VALUES]; HISTORY];

/// Pairs a target keeps at most: the neighbour grid's cells. Beyond them (a target whose grid
/// changed often within 16 steps) the pair last seen longest ago is forgotten.
const PAIRS_KEPT: usize = super::SLOTS - 1;

/// The kept per-step values of one target against its neighbours.
#[derive(Debug, Clone, Default)]
pub struct PairMemory {
    pairs: Vec<Remembered>,
}

/// One neighbour's kept values.
#[derive(Debug, Clone)]
struct Remembered {
    /// The neighbour's vehicle id.
    agent: u32,
    /// The last step kept: the values of steps `last - 15 ..= last` are.
    last: i64,
    /// The values of step `s` at `s mod 16`.
    values: PairSteps,
}

impl PairMemory {
    /// Forgets every pair (the target's ring is taken by another agent).
    pub fn clear(&mut self) {
        self.pairs.clear();
    }

    /// Pairs kept.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether no pair is kept.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// The per-step values of the target against `agent` over the 16 history steps ending at
    /// `step`, oldest first, into `out`. `target` and `agent` are their [`AgentSteps`] ending at
    /// `step`. Only the steps this memory does not keep for the pair are computed.
    pub fn window(&mut self, step: i64, target: &AgentSteps, agent: &AgentSteps, out: &mut PairSteps) {
        let first = step - (HISTORY as i64 - 1);
        let at = match self.pairs.iter().position(|p| p.agent == agent.vehicle) {
            Some(at) => at,
            None => {
                self.make_room(first);
                let unknown =
                    Remembered { agent: agent.vehicle, last: first - 1, values: [[0.0; STEP_PAIR_VALUES]; HISTORY] };
                self.pairs.push(unknown);
                self.pairs.len() - 1
            }
        };
        let pair = &mut self.pairs[at];
        // A cache's steps only move forward; a later step kept than asked is recomputed all the same.
        let from = if pair.last > step { first } else { (pair.last + 1).max(first) };
        let (target_history, agent_history) = (&target.states[2..], &agent.states[2..]);
        for s in from..=step {
            let k = (s - first) as usize;
            pair.values[ring_index(s)] = pair_step(target_history[k].as_ref(), agent_history[k].as_ref());
        }
        pair.last = step;
        for (k, o) in out.iter_mut().enumerate() {
            *o = pair.values[ring_index(first + k as i64)];
        }
    }

    /// Makes room for one more pair without growing past [`PAIRS_KEPT`]: pairs with no kept
    /// step from `first` on are forgotten, then, if still full, the one last seen longest ago.
    fn make_room(&mut self, first: i64) {
        if self.pairs.capacity() == 0 {
            self.pairs.reserve_exact(PAIRS_KEPT);
        }
        self.pairs.retain(|p| p.last >= first);
        if self.pairs.len() >= PAIRS_KEPT
            && let Some(oldest) = (0..self.pairs.len()).min_by_key(|&k| self.pairs[k].last)
        {
            self.pairs.swap_remove(oldest);
        }
    }
}

/// Where step `s` is kept in a pair's values.
fn ring_index(s: i64) -> usize {
    s.rem_euclid(HISTORY as i64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::windows::State;
    use crate::features::STEPS_KEPT;
    use crate::features::safety::pair_steps;

    /// The steps of a vehicle ending at `step`, present where `present(s)`, at 20 m/s plus a
    /// wobble so that every value differs from step to step.
    fn steps(vehicle: u32, step: i64, offset: f32, present: impl Fn(i64) -> bool) -> AgentSteps {
        let first = step - (STEPS_KEPT as i64 - 1);
        let mut out = AgentSteps { vehicle, ..AgentSteps::default() };
        for (k, state) in out.states.iter_mut().enumerate() {
            let s = first + k as i64;
            let t = s as f32 * 0.2;
            let wobble = (s as f32 * (0.7 + vehicle as f32)).sin();
            *state = present(s).then_some(State {
                s: offset + (20.0 + vehicle as f32) * t,
                d: 0.5 * wobble,
                v_s: 20.0 + vehicle as f32 + wobble,
                a_s: wobble,
                ..State::default()
            });
        }
        out
    }

    /// Over 60 steps, with neighbours leaving and coming back, more neighbours than the memory
    /// keeps, and the target itself missing for a while, every window's values are the ones
    /// computed from scratch, bit for bit.
    #[test]
    fn kept_values_are_the_values_from_scratch() {
        let mut memory = PairMemory::default();
        let mut out = [[0.0; STEP_PAIR_VALUES]; HISTORY];
        for step in 20..80i64 {
            let target = steps(0, step, 0.0, |s| !(40..44).contains(&s));
            // Neighbour k is in the grid at steps where (step + k) % 7 != 0, 50 of them in turn.
            let first = (step % 50) as u32;
            for vehicle in (first..first + 12).map(|v| v + 1) {
                if (step + i64::from(vehicle)) % 7 == 0 {
                    continue;
                }
                let agent = steps(vehicle, step, 10.0 * vehicle as f32, |s| (s + i64::from(vehicle)) % 5 != 0);
                memory.window(step, &target, &agent, &mut out);
                let scratch = pair_steps(&target.states[2..], &agent.states[2..]);
                for (k, (kept, full)) in out.iter().zip(scratch).enumerate() {
                    let full = [full[0], full[3], full[4]];
                    assert_eq!(kept.map(f32::to_bits), full.map(f32::to_bits), "step {step}, vehicle {vehicle}, k {k}");
                }
            }
            assert!(memory.len() <= PAIRS_KEPT);
        }
        assert!(!memory.is_empty());
    }
}
