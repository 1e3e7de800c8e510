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

/// Nanoseconds per 5 Hz step.
pub const STEP_NS: u64 = 200_000_000;

/// The 5 Hz feature cache of one perception stream fed with raw frames.
#[derive(Debug, Clone)]
pub struct StreamFeatures {
    features: OnlineFeatures,
    previous: Option<(u64, Vec<(u32, State)>)>,
    max_gap_ns: u64,
}

impl StreamFeatures {
    /// A cache for frames nominally `frame_period_ns` apart: two frames further apart than 1.5
    /// periods are not interpolated between (the same rule as the offline resampling).
    pub fn new(frame_period_ns: u64) -> Self {
        Self { features: OnlineFeatures::new(), previous: None, max_gap_ns: frame_period_ns.saturating_mul(3) / 2 }
    }

    /// The 5 Hz cache.
    pub fn features(&self) -> &OnlineFeatures {
        &self.features
    }

    /// Adds the frame measured at `t_ns` (nanoseconds on any fixed time base, the frame
    /// timestamps of the wire for example: integers, so grid times are exact at any epoch);
    /// returns how many 5 Hz steps it completed. Step `k` is the time `k * 0.2 s`.
    ///
    /// # Errors
    /// [`FeatureError::TimeBackwards`] when `t_ns` is not after the previous frame's time (the
    /// steps of the error are in milliseconds), [`FeatureError::NonFinite`] for a NaN or infinite
    /// state; the cache is unchanged then.
    pub fn observe(&mut self, t_ns: u64, agents: &[(u32, State)]) -> Result<usize, FeatureError> {
        if let Some((t_prev, _)) = self.previous.as_ref().filter(|(p, _)| t_ns <= *p) {
            let ms = |ns: u64| (ns / 1_000_000) as i64;
            return Err(FeatureError::TimeBackwards { previous: ms(*t_prev), got: ms(t_ns) });
        }
        for (id, s) in agents {
            super::safety::check_finite(*id, s)?;
        }
        let mut now = agents.to_vec();
        now.sort_by_key(|(id, _)| *id);
        let last_k = t_ns / STEP_NS;
        let first_k = match &self.previous {
            Some((t_prev, _)) => t_prev / STEP_NS + 1,
            None => t_ns.div_ceil(STEP_NS),
        };
        let mut steps = 0;
        for k in first_k..=last_k {
            let t = k * STEP_NS;
            if t == t_ns {
                self.features.observe(k as i64, &now)?;
                steps += 1;
                continue;
            }
            let Some((t_prev, before)) = &self.previous else { continue };
            if t_ns - t_prev > self.max_gap_ns {
                continue;
            }
            let w = ((t - t_prev) as f64 / (t_ns - t_prev) as f64) as f32;
            let scene: Vec<(u32, State)> = before
                .iter()
                .filter_map(|(id, b)| {
                    let after = &now[now.binary_search_by_key(id, |(j, _)| *j).ok()?].1;
                    Some((*id, b.lerp(after, w)))
                })
                .collect();
            self.features.observe(k as i64, &scene)?;
            steps += 1;
        }
        self.previous = Some((t_ns, now));
        Ok(steps)
    }
}
