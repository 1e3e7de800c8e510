//! Lateral wander for simulated vehicles.
//!
//! SUMO's lane-based model keeps every vehicle on its lane's centre line except while it changes
//! lanes, so its lateral speed is exactly zero most of the time, where real drivers (and real
//! trackers) wander across their lane by tens of centimetres. The generator adds to each vehicle
//! a smooth wander of its own: the sum of three sinusoids with frequencies drawn in 0.05 to 0.3
//! Hz, random phases and amplitudes up to `amplitude` metres each, with its exact derivative
//! added to the lateral speed. Drawn from the run's seed and the vehicle id, so a dataset is
//! reproducible.

use crate::data::{Recording, finite_differences};
use crate::random::{SplitMix64, mix};

/// Sinusoids per vehicle.
const COMPONENTS: usize = 3;
/// Frequency range of the sinusoids, Hz.
const FREQUENCY_HZ: (f64, f64) = (0.05, 0.3);

/// Adds lateral wander of at most `amplitude` metres per component to every track of
/// `recording` (`d`, `v_d` and, recomputed from `v_d`, `a_d`); `amplitude = 0` leaves it as it is.
pub fn add(recording: &mut Recording, amplitude: f64, seed: u64) {
    if amplitude <= 0.0 {
        return;
    }
    for track in &mut recording.tracks {
        let mut rng = SplitMix64::new(mix(seed ^ u64::from(track.id).rotate_left(32)));
        let waves: [(f64, f64, f64); COMPONENTS] = std::array::from_fn(|_| {
            let omega = std::f64::consts::TAU * rng.between(FREQUENCY_HZ.0, FREQUENCY_HZ.1);
            (rng.between(0.3, 1.0) * amplitude, omega, rng.between(0.0, std::f64::consts::TAU))
        });
        for p in &mut track.points {
            let (mut d, mut v) = (0.0, 0.0);
            for (a, omega, phase) in waves {
                d += a * (omega * p.t + phase).sin();
                v += a * omega * (omega * p.t + phase).cos();
            }
            p.state.d += d as f32;
            p.state.v_d += v as f32;
        }
        let t: Vec<f64> = track.points.iter().map(|p| p.t).collect();
        let v_d: Vec<f32> = track.points.iter().map(|p| p.state.v_d).collect();
        for (p, a) in track.points.iter_mut().zip(finite_differences(&t, &v_d)) {
            p.state.a_d = a;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Source, State, Track, TrackPoint};
    use cogtraj_proto::AgentKind;

    fn recording() -> Recording {
        Recording {
            name: "r".into(),
            source: Source::Sumo,
            sample_rate_hz: 10.0,
            tracks: (0..2)
                .map(|id| Track {
                    id,
                    kind: AgentKind::Human,
                    profile: None,
                    length: 4.5,
                    width: 1.8,
                    points: (0..600)
                        .map(|i| TrackPoint { t: i as f64 * 0.1, state: State { d: 3.66, ..State::default() } })
                        .collect(),
                })
                .collect(),
        }
    }

    /// The wander stays within its amplitude, its speed is the derivative of its offset, and
    /// two vehicles wander differently.
    #[test]
    fn wander_is_bounded_smooth_and_per_vehicle() {
        let mut r = recording();
        add(&mut r, 0.15, 1);
        let p = &r.tracks[0].points;
        assert!(p.iter().all(|p| (p.state.d - 3.66).abs() <= 3.0 * 0.15 + 1e-5));
        assert!(p.iter().any(|p| (p.state.d - 3.66).abs() > 0.05), "it moves");
        for w in p.windows(3) {
            let numeric = (w[2].state.d - w[0].state.d) / 0.2;
            assert!((numeric - w[1].state.v_d).abs() < 0.02, "{numeric} against {}", w[1].state.v_d);
        }
        assert_ne!(r.tracks[0].points[100].state.d, r.tracks[1].points[100].state.d);
        let mut unchanged = recording();
        add(&mut unchanged, 0.0, 1);
        assert_eq!(unchanged, recording());
    }
}
