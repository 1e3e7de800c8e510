//! [`StreamFeatures`]: perception frames at their own rate in, the 5 Hz steps of
//! [`OnlineFeatures`] out.
//!
//! Frames arrive with their own timestamps (10 Hz, 25 Hz, jittered). Each 5 Hz grid time
//! `t = k * 0.2 s` is filled exactly as the offline resampling fills it: the frame at that time if
//! there is one, else linear interpolation between the two frames around it for every agent in
//! both, provided they are at most `max_gap_s` apart. Grid steps no frame pair covers are left
//! out; [`OnlineFeatures`] then fills runs of up to 8 of them when the next step arrives, like the
//! drop-k test sets.

use super::FeatureError;
use super::online::OnlineFeatures;
use crate::data::State;
use crate::data::windows::STEP_S;

/// The 5 Hz feature cache of one perception stream fed with raw frames.
#[derive(Debug, Clone)]
pub struct StreamFeatures {
    features: OnlineFeatures,
    previous: Option<(f64, Vec<(u32, State)>)>,
    max_gap_s: f64,
}

impl StreamFeatures {
    /// A cache for frames nominally `frame_period_s` apart: two frames further apart than 1.5
    /// periods are not interpolated between (the same rule as the offline resampling).
    pub fn new(frame_period_s: f64) -> Self {
        Self { features: OnlineFeatures::new(), previous: None, max_gap_s: 1.5 * frame_period_s }
    }

    /// The 5 Hz cache.
    pub fn features(&self) -> &OnlineFeatures {
        &self.features
    }

    /// Adds the frame measured at `t_s` (seconds on any fixed time base); returns how many 5 Hz
    /// steps it completed.
    ///
    /// # Errors
    /// [`FeatureError::TimeBackwards`] when `t_s` is not after the previous frame's time (the
    /// step of the error is in milliseconds), [`FeatureError::NonFinite`] for a NaN or infinite
    /// state; the cache is unchanged then.
    pub fn observe(&mut self, t_s: f64, agents: &[(u32, State)]) -> Result<usize, FeatureError> {
        if let Some((t_prev, _)) = self.previous.as_ref().filter(|(p, _)| t_s <= *p) {
            return Err(FeatureError::TimeBackwards { previous: (t_prev * 1e3) as i64, got: (t_s * 1e3) as i64 });
        }
        for (id, s) in agents {
            super::safety::check_finite(*id, s)?;
        }
        let mut now = agents.to_vec();
        now.sort_by_key(|(id, _)| *id);
        let last_k = (t_s / STEP_S + 1e-9).floor() as i64;
        let first_k = match &self.previous {
            Some((t_prev, _)) => (t_prev / STEP_S + 1e-9).floor() as i64 + 1,
            None => (t_s / STEP_S - 1e-9).ceil() as i64,
        };
        let mut steps = 0;
        for k in first_k..=last_k {
            let t = k as f64 * STEP_S;
            if (t_s - t).abs() <= 1e-9 {
                self.features.observe(k, &now)?;
                steps += 1;
                continue;
            }
            let Some((t_prev, before)) = &self.previous else { continue };
            if t_s - t_prev > self.max_gap_s + 1e-9 {
                continue;
            }
            let w = ((t - t_prev) / (t_s - t_prev)) as f32;
            let scene: Vec<(u32, State)> = before
                .iter()
                .filter_map(|(id, b)| {
                    let after = &now[now.binary_search_by_key(id, |(j, _)| *j).ok()?].1;
                    Some((*id, b.lerp(after, w)))
                })
                .collect();
            self.features.observe(k, &scene)?;
            steps += 1;
        }
        self.previous = Some((t_s, now));
        Ok(steps)
    }
}
