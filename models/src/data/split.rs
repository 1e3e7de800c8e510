//! Train / validation / test assignment by vehicle, never by window.
//!
//! A vehicle's split is a pure function of its recording's name, its id and a seed (a 64-bit
//! FNV-1a hash), so every window of one vehicle lands in the same split, whatever the order in
//! which recordings are read, and the assignment is reproducible.

use serde::{Deserialize, Serialize};

/// The three splits, 70 / 10 / 20 % of vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Split {
    /// 70 % of vehicles.
    Train,
    /// 10 % of vehicles.
    Validation,
    /// 20 % of vehicles.
    Test,
}

impl Split {
    /// All splits, in order.
    pub const ALL: [Split; 3] = [Split::Train, Split::Validation, Split::Test];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn vehicle_hash(recording: &str, vehicle: u32, seed: u64, salt: u8) -> u64 {
    let bytes = recording.bytes().chain([0, salt]).chain(vehicle.to_le_bytes()).chain(seed.to_le_bytes());
    fnv1a(bytes)
}

/// The split of vehicle `vehicle` of recording `recording`.
pub fn split_of(recording: &str, vehicle: u32, seed: u64) -> Split {
    match vehicle_hash(recording, vehicle, seed, 1) % 100 {
        0..70 => Split::Train,
        70..80 => Split::Validation,
        _ => Split::Test,
    }
}

/// Whether a vehicle belongs to the limited-data training subset: a quarter of the vehicles,
/// chosen independently of the split.
pub fn in_quarter_subset(recording: &str, vehicle: u32, seed: u64) -> bool {
    vehicle_hash(recording, vehicle, seed, 2).is_multiple_of(4)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_split_shares_are_near_70_10_20() {
        let mut counts = [0u32; 3];
        for v in 0..20_000 {
            counts[split_of("rec", v, 7) as usize] += 1;
        }
        let share = |i: usize| counts[i] as f64 / 20_000.0;
        assert!(
            (share(0) - 0.7).abs() < 0.02 && (share(1) - 0.1).abs() < 0.02 && (share(2) - 0.2).abs() < 0.02,
            "{counts:?}"
        );
        let quarter = (0..20_000).filter(|&v| in_quarter_subset("rec", v, 7)).count() as f64 / 20_000.0;
        assert!((quarter - 0.25).abs() < 0.02, "{quarter}");
    }

    #[test]
    fn the_split_depends_on_recording_and_seed() {
        let differs = |f: &dyn Fn(u32) -> bool| (0..200).any(f);
        assert!(differs(&|v| split_of("a", v, 1) != split_of("b", v, 1)));
        assert!(differs(&|v| split_of("a", v, 1) != split_of("a", v, 2)));
        assert_eq!(split_of("a", 5, 1), split_of("a", 5, 1));
    }
}
