//! Priority-Aware vectors (paper section 4.2): `S`, an agent's own step deltas
//! `(dp, dv, da)` between consecutive steps, and `P`, the agent minus the target `(p, v, a)` at
//! the same step. Road-aligned, so translation-invariant: a past step's vectors never change.

use crate::data::windows::State;

/// Numbers per agent and step in `S` and in `P`: s, d, v_s, v_d, a_s, a_d.
pub const PRIORITY_FEATURES: usize = 6;

fn fields(s: &State) -> [f32; PRIORITY_FEATURES] {
    [s.s, s.d, s.v_s, s.v_d, s.a_s, s.a_d]
}

fn minus(a: &State, b: &State) -> [f32; PRIORITY_FEATURES] {
    let (a, b) = (fields(a), fields(b));
    std::array::from_fn(|k| a[k] - b[k])
}

/// `S` at a step: this step minus the previous one; zero when either is unknown.
pub fn step_delta(now: Option<&State>, previous: Option<&State>) -> [f32; PRIORITY_FEATURES] {
    match (now, previous) {
        (Some(n), Some(p)) => minus(n, p),
        _ => [0.0; PRIORITY_FEATURES],
    }
}

/// `P` at a step: the agent minus the target; zero when either is unknown.
pub fn relative(agent: Option<&State>, target: Option<&State>) -> [f32; PRIORITY_FEATURES] {
    match (agent, target) {
        (Some(a), Some(t)) => minus(a, t),
        _ => [0.0; PRIORITY_FEATURES],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deltas_and_relative_vectors_by_hand() {
        let a = State { s: 10.0, d: 3.66, v_s: 20.0, v_d: 0.5, a_s: 1.0, a_d: 0.0, lane: 1 };
        let b = State { s: 14.0, d: 3.66, v_s: 21.0, v_d: 0.0, a_s: 0.5, a_d: 0.1, lane: 1 };
        assert_eq!(step_delta(Some(&b), Some(&a)), [4.0, 0.0, 1.0, -0.5, -0.5, 0.1]);
        assert_eq!(relative(Some(&a), Some(&b)), [-4.0, 0.0, -1.0, 0.5, 0.5, -0.1]);
        assert_eq!(step_delta(Some(&b), None), [0.0; 6]);
    }
}
