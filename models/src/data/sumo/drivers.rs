//! Who drives: the SUMO vehicle types of a run.
//!
//! [`Drivers::Profiles`] is the original generator's population, five fixed types (three Krauss
//! humans, ACC, CACC). [`Drivers::Sampled`] draws every human type's parameters from
//! distributions, so that no two types drive alike: desired speed (SUMO's `speedFactor` on the
//! 29 m/s limit), time headway `tau`, maximum acceleration and deceleration, driver imperfection
//! `sigma`, standstill gap, and lane-change eagerness (`lcSpeedGain`, `lcAssertive`,
//! `lcKeepRight`). The distributions are chosen so that the generated traffic's speed,
//! acceleration, headway and lane-change distributions come near NGSIM US-101's (`cogtraj data
//! compare`; the figures are in `docs/results.md`). A sampled type's name is its nearest profile
//! and a number (`cautious-17`): `tau` at least 1.4 s is cautious, below 0.85 s aggressive.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::data::DriverProfile;
use crate::random::SplitMix64;

/// The driver population of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Drivers {
    /// The five fixed types of the data README (30 / 45 / 25 % cautious / normal / aggressive of
    /// the humans).
    Profiles,
    /// `types` human types, each drawn from the distributions of this module, plus `types / 8`
    /// ACC and as many CACC types with their headway drawn.
    Sampled {
        /// Human types per run.
        types: u32,
    },
}

impl Drivers {
    /// The `vTypeDistribution` called `mix` for one run, `automated_share` of it automated;
    /// sampled parameters come from `seed`.
    pub fn xml(self, automated_share: f64, seed: u64) -> String {
        let human = (1.0 - automated_share).clamp(0.0, 1.0);
        let automated = automated_share.clamp(0.0, 1.0) / 2.0;
        let mut out = String::from("  <vTypeDistribution id=\"mix\">\n");
        match self {
            Drivers::Profiles => {
                for (profile, share, attrs) in [
                    (
                        DriverProfile::Cautious,
                        human * 0.3,
                        r#"carFollowModel="Krauss" tau="1.6" accel="1.8" decel="3.5" minGap="3.0" sigma="0.5" speedFactor="0.92" lcAssertive="0.7""#,
                    ),
                    (
                        DriverProfile::Normal,
                        human * 0.45,
                        r#"carFollowModel="Krauss" tau="1.2" accel="2.5" decel="4.5" minGap="2.5" sigma="0.4""#,
                    ),
                    (
                        DriverProfile::Aggressive,
                        human * 0.25,
                        r#"carFollowModel="Krauss" tau="0.9" accel="3.2" decel="5.5" minGap="1.8" sigma="0.3" speedFactor="1.10" lcAssertive="2.0" lcSpeedGain="2.5""#,
                    ),
                    (
                        DriverProfile::Acc,
                        automated,
                        r#"carFollowModel="ACC" tau="1.2" accel="2.0" decel="4.0" minGap="2.5" sigma="0""#,
                    ),
                    (
                        DriverProfile::Cacc,
                        automated,
                        r#"carFollowModel="CACC" tau="0.6" accel="2.0" decel="4.0" minGap="2.0" sigma="0""#,
                    ),
                ] {
                    out += &v_type(profile.sumo_type(), share, attrs);
                }
            }
            Drivers::Sampled { types } => {
                let types = types.max(1);
                let mut rng = SplitMix64::new(seed ^ 0x5EED_D41E);
                for k in 0..types {
                    let driver = HumanDriver::draw(&mut rng);
                    let name = format!("{}-{k}", driver.profile().sumo_type());
                    out += &v_type(&name, human / f64::from(types), &driver.attributes());
                }
                let automated_types = (types / 8).max(1);
                for k in 0..automated_types {
                    for (profile, model, tau) in [
                        (DriverProfile::Acc, "ACC", clamped(&mut rng, 1.2, 0.2, 0.8, 1.8)),
                        (DriverProfile::Cacc, "CACC", clamped(&mut rng, 0.7, 0.1, 0.5, 1.0)),
                    ] {
                        let attrs = format!(
                            "carFollowModel=\"{model}\" tau=\"{tau:.2}\" accel=\"2.0\" decel=\"4.0\" minGap=\"2.0\" sigma=\"0\" speedFactor=\"{:.3}\"",
                            clamped(&mut rng, 1.0, 0.05, 0.9, 1.1)
                        );
                        let name = format!("{}-{k}", profile.sumo_type());
                        out += &v_type(&name, automated / f64::from(automated_types), &attrs);
                    }
                }
            }
        }
        out + "  </vTypeDistribution>\n"
    }
}

fn v_type(id: &str, probability: f64, attrs: &str) -> String {
    format!("    <vType id=\"{id}\" probability=\"{probability:.5}\" length=\"4.5\" width=\"1.8\" {attrs}/>\n")
}

/// A normal draw of mean `mean` and deviation `sd`, clamped to `[low, high]`.
fn clamped(rng: &mut SplitMix64, mean: f64, sd: f64, low: f64, high: f64) -> f64 {
    (mean + sd * rng.normal()).clamp(low, high)
}

/// One sampled human driver (Krauss car following with imperfection, LC2013 lane changing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HumanDriver {
    /// Desired speed as a factor of the limit.
    pub speed_factor: f64,
    /// Desired time headway, seconds.
    pub tau: f64,
    /// Maximum acceleration, m/s².
    pub accel: f64,
    /// Comfortable deceleration, m/s².
    pub decel: f64,
    /// Driver imperfection in [0, 1].
    pub sigma: f64,
    /// Standstill gap, metres.
    pub min_gap: f64,
    /// Eagerness to change lanes for speed (LC2013, 1 is SUMO's default).
    pub lc_speed_gain: f64,
    /// Willingness to accept small gaps (LC2013, 1 is SUMO's default).
    pub lc_assertive: f64,
    /// Eagerness to return to the right (LC2013, 1 is SUMO's default).
    pub lc_keep_right: f64,
}

impl HumanDriver {
    /// One draw: headway log-normal around 1.0 s (US-101's median time headway is 1.5 s,
    /// gap included), desired speed normal around the limit, imperfection 0.3 to 0.8 (NGSIM's
    /// accelerations spread wider than SUMO's), lane-change eagerness log-normal well below SUMO's
    /// defaults (US-101 vehicles change lanes about 0.6 times a minute).
    pub fn draw(rng: &mut SplitMix64) -> Self {
        let log_normal = |rng: &mut SplitMix64, median: f64, sd: f64, low: f64, high: f64| {
            (median * (sd * rng.normal()).exp()).clamp(low, high)
        };
        Self {
            speed_factor: clamped(rng, 1.0, 0.1, 0.75, 1.25),
            tau: log_normal(rng, 1.0, 0.3, 0.5, 2.2),
            accel: clamped(rng, 2.2, 0.6, 1.0, 3.5),
            decel: clamped(rng, 3.8, 0.7, 2.0, 5.5),
            sigma: rng.between(0.3, 0.8),
            min_gap: clamped(rng, 2.0, 0.5, 1.0, 3.5),
            lc_speed_gain: log_normal(rng, 0.35, 0.5, 0.05, 2.0),
            lc_assertive: log_normal(rng, 1.0, 0.3, 0.4, 2.5),
            lc_keep_right: log_normal(rng, 0.3, 0.5, 0.05, 1.5),
        }
    }

    /// The profile a person would call this driver by its headway.
    pub fn profile(&self) -> DriverProfile {
        if self.tau >= 1.4 {
            DriverProfile::Cautious
        } else if self.tau < 0.85 {
            DriverProfile::Aggressive
        } else {
            DriverProfile::Normal
        }
    }

    /// The `vType` attributes.
    pub fn attributes(&self) -> String {
        let mut s = String::from("carFollowModel=\"Krauss\"");
        let _ = write!(
            s,
            " tau=\"{:.2}\" accel=\"{:.2}\" decel=\"{:.2}\" sigma=\"{:.2}\" minGap=\"{:.2}\" speedFactor=\"{:.3}\" lcSpeedGain=\"{:.2}\" lcAssertive=\"{:.2}\" lcKeepRight=\"{:.2}\"",
            self.tau,
            self.accel,
            self.decel,
            self.sigma,
            self.min_gap,
            self.speed_factor,
            self.lc_speed_gain,
            self.lc_assertive,
            self.lc_keep_right
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_types_differ_name_their_profile_and_share_the_mix() {
        let xml = Drivers::Sampled { types: 40 }.xml(0.2, 3);
        let types: Vec<&str> = xml.lines().filter(|l| l.contains("<vType ")).collect();
        assert_eq!(types.len(), 40 + 2 * 5);
        let total: f64 = types
            .iter()
            .map(|l| {
                let p = l.split("probability=\"").nth(1).and_then(|r| r.split('"').next()).unwrap();
                p.parse::<f64>().unwrap()
            })
            .sum();
        assert!((total - 1.0).abs() < 1e-3, "{total}");
        let taus: std::collections::BTreeSet<&str> =
            types.iter().filter_map(|l| l.split("tau=\"").nth(1).and_then(|r| r.split('"').next())).collect();
        assert!(taus.len() > 20, "headways are drawn, not fixed: {taus:?}");
        for l in &types {
            let id = l.split("id=\"").nth(1).and_then(|r| r.split('"').next()).unwrap();
            assert!(DriverProfile::from_sumo_type(id).is_some(), "{id} names a profile");
        }
        assert_eq!(xml, Drivers::Sampled { types: 40 }.xml(0.2, 3), "a seed gives the same types");
        assert_ne!(xml, Drivers::Sampled { types: 40 }.xml(0.2, 4));
    }

    #[test]
    fn the_profiles_are_the_five_fixed_types() {
        let xml = Drivers::Profiles.xml(0.2, 1);
        for p in DriverProfile::ALL {
            assert!(xml.contains(&format!("id=\"{}\"", p.sumo_type())), "{p:?}");
        }
    }
}
