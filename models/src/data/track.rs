//! The one track representation every loader produces.

use cogtraj_proto::AgentKind;
use serde::{Deserialize, Serialize};

/// Where a recording comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Source {
    /// NGSIM trajectory CSV.
    Ngsim,
    /// HighD drone recordings.
    HighD,
    /// CommonRoad scenario XML.
    CommonRoad,
    /// SUMO floating-car data.
    Sumo,
}

/// The driver model behind a vehicle, where the source knows it (SUMO does).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DriverProfile {
    /// Human, long headway, soft acceleration, reluctant lane changes.
    Cautious,
    /// Human, average.
    Normal,
    /// Human, short headway, hard acceleration, eager lane changes.
    Aggressive,
    /// Automated, adaptive cruise control.
    Acc,
    /// Automated, cooperative adaptive cruise control.
    Cacc,
}

impl DriverProfile {
    /// Every profile, in a fixed order.
    pub const ALL: [DriverProfile; 5] = [Self::Cautious, Self::Normal, Self::Aggressive, Self::Acc, Self::Cacc];

    /// The SUMO vehicle type id that carries this profile.
    pub fn sumo_type(self) -> &'static str {
        match self {
            Self::Cautious => "cautious",
            Self::Normal => "normal",
            Self::Aggressive => "aggressive",
            Self::Acc => "acc",
            Self::Cacc => "cacc",
        }
    }

    /// The profile a SUMO vehicle type id names: the profile's own type (`normal`) or a type
    /// sampled near it (`normal-12`).
    pub fn from_sumo_type(name: &str) -> Option<Self> {
        let base = name.split_once('-').map_or(name, |(base, _)| base);
        Self::ALL.into_iter().find(|p| p.sumo_type() == base)
    }

    /// Who drives a vehicle of this profile.
    pub fn kind(self) -> AgentKind {
        match self {
            Self::Cautious | Self::Normal | Self::Aggressive => AgentKind::Human,
            Self::Acc | Self::Cacc => AgentKind::Automated,
        }
    }
}

/// A vehicle's road-aligned state, its reference point the centre of its box.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct State {
    /// Longitudinal position, metres, growing in the driving direction.
    pub s: f32,
    /// Lateral position, metres, positive to the left.
    pub d: f32,
    /// Longitudinal velocity, m/s.
    pub v_s: f32,
    /// Lateral velocity, m/s.
    pub v_d: f32,
    /// Longitudinal acceleration, m/s^2.
    pub a_s: f32,
    /// Lateral acceleration, m/s^2.
    pub a_d: f32,
    /// Lane index, growing to the left (the source's numbering, reoriented where needed).
    pub lane: i32,
}

impl State {
    /// `self + (other - self) * w` for the continuous fields; the lane of the nearer state.
    pub fn lerp(&self, other: &State, w: f32) -> State {
        let l = |a: f32, b: f32| a + (b - a) * w;
        State {
            s: l(self.s, other.s),
            d: l(self.d, other.d),
            v_s: l(self.v_s, other.v_s),
            v_d: l(self.v_d, other.v_d),
            a_s: l(self.a_s, other.a_s),
            a_d: l(self.a_d, other.a_d),
            lane: if w < 0.5 { self.lane } else { other.lane },
        }
    }
}

impl From<&cogtraj_proto::AgentState> for State {
    /// The road-aligned part of a wire state (perception frames use the same axes and units).
    fn from(a: &cogtraj_proto::AgentState) -> Self {
        State { s: a.s, d: a.d, v_s: a.v_s, v_d: a.v_d, a_s: a.a_s, a_d: a.a_d, lane: a.lane }
    }
}

/// One timed state of a vehicle as its source recorded it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackPoint {
    /// Time since the recording's start, seconds.
    pub t: f64,
    /// The state at that time.
    pub state: State,
}

/// One vehicle's trajectory: points strictly increasing in time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Track {
    /// Vehicle id, unique within its recording.
    pub id: u32,
    /// Who drives it.
    pub kind: AgentKind,
    /// Driver model, where known.
    pub profile: Option<DriverProfile>,
    /// Length, metres.
    pub length: f32,
    /// Width, metres.
    pub width: f32,
    /// The states, strictly increasing in `t`.
    pub points: Vec<TrackPoint>,
}

/// Vehicles recorded together on one road section, one driving direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recording {
    /// A name unique among the recordings of a dataset (file stem, direction, seed).
    pub name: String,
    /// Where it comes from.
    pub source: Source,
    /// Sampling rate of the source, Hz.
    pub sample_rate_hz: f64,
    /// The vehicles.
    pub tracks: Vec<Track>,
}

/// Fills `v` and `a` from `x` sampled at times `t`: central differences inside, one-sided at
/// the ends. Used where a source gives positions without the matching velocity or acceleration.
pub fn finite_differences(t: &[f64], x: &[f32]) -> Vec<f32> {
    let n = x.len();
    if n < 2 {
        return vec![0.0; n];
    }
    (0..n)
        .map(|i| {
            let (a, b) = if i == 0 {
                (0, 1)
            } else if i == n - 1 {
                (n - 2, n - 1)
            } else {
                (i - 1, i + 1)
            };
            ((x[b] - x[a]) as f64 / (t[b] - t[a])) as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// x = t^2 sampled at t = 0, 1, 2, 3: central differences at t = 1, 2 are 2 and 4 (exact for
    /// a parabola); the ends are one-sided, 1 and 5.
    #[test]
    fn finite_differences_of_a_parabola() {
        let t = [0.0, 1.0, 2.0, 3.0];
        let x = [0.0, 1.0, 4.0, 9.0];
        assert_eq!(finite_differences(&t, &x), [1.0, 2.0, 4.0, 5.0]);
    }

    #[test]
    fn sumo_type_names_round_trip() {
        for p in DriverProfile::ALL {
            assert_eq!(DriverProfile::from_sumo_type(p.sumo_type()), Some(p));
        }
        assert_eq!(DriverProfile::Cacc.kind(), AgentKind::Automated);
    }
}
