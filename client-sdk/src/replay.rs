//! [`HighwayScene`]: a synthetic multi-lane highway that moves like traffic, for demos and load
//! tests when no perception stack is at hand.
//!
//! Vehicles follow the car ahead with the Intelligent Driver Model (IDM: Treiber, Hennecke and
//! Helbing 2000), change lanes now and then with a smooth 4 s lateral motion, and leave the
//! road's end to re-enter at its start under a new id. Everything is driven by one seeded
//! generator, so a seed always gives the same traffic.

use cogtraj_proto::{AgentKind, AgentState};

/// Settings of a [`HighwayScene`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HighwayConfig {
    /// Number of lanes. Default 4.
    pub lanes: u32,
    /// Lane width, metres. Default 3.66 (12 ft, as on US-101).
    pub lane_width: f32,
    /// Length of road simulated, metres. Default 600.
    pub road_length: f32,
    /// Vehicles on the road at any time. Default 40.
    pub vehicles: u32,
    /// Desired speed of the average driver, m/s. Default 28.
    pub desired_speed: f32,
    /// Share of automated vehicles, 0 to 1. Default 0.2.
    pub automated_share: f32,
    /// Seed of the generator. Default 7.
    pub seed: u64,
}

impl Default for HighwayConfig {
    fn default() -> Self {
        Self {
            lanes: 4,
            lane_width: 3.66,
            road_length: 600.0,
            vehicles: 40,
            desired_speed: 28.0,
            automated_share: 0.2,
            seed: 7,
        }
    }
}

/// Seconds a lane change takes.
const LANE_CHANGE_S: f32 = 4.0;
/// IDM: maximum acceleration (m/s^2), comfortable deceleration (m/s^2), minimum gap (m),
/// time headway (s).
const IDM_A: f32 = 1.5;
const IDM_B: f32 = 2.0;
const IDM_S0: f32 = 2.0;
const IDM_T: f32 = 1.4;

#[derive(Debug, Clone, Copy)]
struct Vehicle {
    state: AgentState,
    desired_speed: f32,
    /// Lane change under way: (from d, to d, seconds elapsed).
    lane_change: Option<(f32, f32, f32)>,
}

/// A deterministic synthetic highway; [`HighwayScene::step`] advances it and yields the states.
#[derive(Debug, Clone)]
pub struct HighwayScene {
    config: HighwayConfig,
    vehicles: Vec<Vehicle>,
    rng: u64,
    next_id: u32,
}

impl HighwayScene {
    /// A highway with the configured number of vehicles spread evenly over the lanes.
    pub fn new(config: HighwayConfig) -> Self {
        let mut scene = Self { config, vehicles: Vec::new(), rng: config.seed ^ 0x9E37_79B9_7F4A_7C15, next_id: 1 };
        let per_lane = config.vehicles.div_ceil(config.lanes.max(1)).max(1);
        let spacing = config.road_length / per_lane as f32;
        for k in 0..config.vehicles {
            let lane = k % config.lanes.max(1);
            let s = (k / config.lanes.max(1)) as f32 * spacing + scene.uniform() * spacing * 0.3;
            let vehicle = scene.spawn(lane, s);
            scene.vehicles.push(vehicle);
        }
        scene
    }

    /// The settings it runs with.
    pub fn config(&self) -> &HighwayConfig {
        &self.config
    }

    /// The current states, one per vehicle.
    pub fn agents(&self) -> impl ExactSizeIterator<Item = &AgentState> {
        self.vehicles.iter().map(|v| &v.state)
    }

    /// Advances the traffic by `dt` seconds.
    pub fn step(&mut self, dt: f32) {
        let n = self.vehicles.len();
        let mut accelerations = vec![0.0f32; n];
        for (i, acceleration) in accelerations.iter_mut().enumerate() {
            *acceleration = self.idm_acceleration(i);
        }
        let lane_width = self.config.lane_width;
        for (v, &a) in self.vehicles.iter_mut().zip(&accelerations) {
            let st = &mut v.state;
            let v_new = (st.v_s + a * dt).max(0.0);
            st.s += 0.5 * (st.v_s + v_new) * dt;
            st.a_s = (v_new - st.v_s) / dt;
            st.v_s = v_new;
            if let Some((from, to, elapsed)) = v.lane_change {
                // d(t) = from + (to - from) (1 - cos(pi t / T)) / 2: smooth start and end.
                let t = (elapsed + dt).min(LANE_CHANGE_S);
                let w = std::f32::consts::PI / LANE_CHANGE_S;
                let d_new = from + (to - from) * 0.5 * (1.0 - (w * t).cos());
                let vd_new = (to - from) * 0.5 * w * (w * t).sin();
                st.a_d = (vd_new - st.v_d) / dt;
                st.v_d = vd_new;
                st.d = d_new;
                st.lane = (st.d / lane_width).round() as i32;
                v.lane_change = (t < LANE_CHANGE_S).then_some((from, to, t));
            } else {
                st.v_d = 0.0;
                st.a_d = 0.0;
            }
        }
        self.maybe_start_lane_change(dt);
        self.respawn_departed();
    }

    fn idm_acceleration(&self, i: usize) -> f32 {
        let me = &self.vehicles[i];
        let lane = me.state.lane;
        let leader = self
            .vehicles
            .iter()
            .filter(|o| o.state.lane == lane && o.state.s > me.state.s)
            .min_by(|a, b| a.state.s.total_cmp(&b.state.s));
        let v = me.state.v_s;
        let free = 1.0 - (v / me.desired_speed).powi(4);
        let interaction = leader.map_or(0.0, |l| {
            let gap = (l.state.s - me.state.s - l.state.length).max(0.1);
            let dv = v - l.state.v_s;
            let s_star = IDM_S0 + (v * IDM_T + v * dv / (2.0 * (IDM_A * IDM_B).sqrt())).max(0.0);
            (s_star / gap).powi(2)
        });
        (IDM_A * (free - interaction)).clamp(-8.0, IDM_A)
    }

    fn maybe_start_lane_change(&mut self, dt: f32) {
        let lanes = self.config.lanes.max(1) as i32;
        let lane_width = self.config.lane_width;
        // About one lane change per vehicle per 40 s.
        let rate = dt / 40.0;
        for i in 0..self.vehicles.len() {
            if self.vehicles[i].lane_change.is_some() || self.uniform() >= rate {
                continue;
            }
            let lane = self.vehicles[i].state.lane;
            let target = if self.uniform() < 0.5 { lane - 1 } else { lane + 1 };
            if !(0..lanes).contains(&target) {
                continue;
            }
            let s = self.vehicles[i].state.s;
            let blocked = self.vehicles.iter().any(|o| o.state.lane == target && (o.state.s - s).abs() < 15.0);
            if !blocked {
                let from = self.vehicles[i].state.d;
                self.vehicles[i].lane_change = Some((from, target as f32 * lane_width, 0.0));
            }
        }
    }

    fn respawn_departed(&mut self) {
        for i in 0..self.vehicles.len() {
            if self.vehicles[i].state.s <= self.config.road_length {
                continue;
            }
            let lane = self.vehicles[i].state.lane.clamp(0, self.config.lanes.max(1) as i32 - 1) as u32;
            // Enter behind the last vehicle of the lane so nobody spawns inside another car.
            let last = self
                .vehicles
                .iter()
                .filter(|o| o.state.lane == lane as i32 && o.state.s <= self.config.road_length)
                .map(|o| o.state.s)
                .fold(f32::INFINITY, f32::min);
            let s = (last - 40.0).min(0.0);
            self.vehicles[i] = self.spawn(lane, s);
        }
    }

    fn spawn(&mut self, lane: u32, s: f32) -> Vehicle {
        let id = self.next_id;
        self.next_id += 1;
        let automated = self.uniform() < self.config.automated_share;
        let kind = if automated { AgentKind::Automated } else { AgentKind::Human };
        let desired_speed = self.config.desired_speed * (0.85 + 0.3 * self.uniform());
        let length = 4.2 + 1.0 * self.uniform();
        let state = AgentState::new(id, kind)
            .with_position(s, lane as f32 * self.config.lane_width)
            .with_velocity(desired_speed * 0.9, 0.0)
            .with_lane(lane as i32);
        Vehicle { state: AgentState { length, ..state }, desired_speed, lane_change: None }
    }

    /// Uniform in [0, 1) from a xorshift64* generator.
    fn uniform(&mut self) -> f32 {
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        let bits = self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40;
        bits as f32 / (1u64 << 24) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_traffic() {
        let mut a = HighwayScene::new(HighwayConfig::default());
        let mut b = HighwayScene::new(HighwayConfig::default());
        for _ in 0..200 {
            a.step(0.1);
            b.step(0.1);
        }
        assert!(a.agents().zip(b.agents()).all(|(x, y)| x == y));
    }

    #[test]
    fn traffic_keeps_moving_with_finite_states_and_unique_ids() {
        let mut scene = HighwayScene::new(HighwayConfig::default());
        for _ in 0..600 {
            scene.step(0.1);
        }
        let mut ids: Vec<u32> = scene.agents().map(|a| a.id).collect();
        assert_eq!(ids.len(), 40);
        assert!(scene.agents().all(|a| a.first_non_finite().is_none()));
        assert!(scene.agents().all(|a| a.v_s >= 0.0 && a.v_s < 40.0));
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 40, "ids are unique");
        assert!(ids.iter().any(|&id| id > 40), "vehicles left the road and new ones entered");
    }
}
