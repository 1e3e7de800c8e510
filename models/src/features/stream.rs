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
    /// Offset of this stream's grid: step `k` is the time `phase_ns + k * 0.2 s`.
    phase_ns: u64,
    /// The last frame's time on the stream's grid, and its agents sorted by id.
    previous_ns: Option<u64>,
    previous: Vec<(u32, State)>,
    /// Buffers kept from frame to frame: the frame's agents sorted, an interpolated scene.
    now: Vec<(u32, State)>,
    scene: Vec<(u32, State)>,
    max_gap_ns: u64,
}

impl StreamFeatures {
    /// A cache for frames nominally `frame_period_ns` apart: two frames further apart than 1.5
    /// periods are not interpolated between (the same rule as the offline resampling).
    pub fn new(frame_period_ns: u64) -> Self {
        Self::with_phase(frame_period_ns, 0)
    }

    /// A cache whose 5 Hz grid is offset by `phase_ns` (taken modulo 0.2 s): step `k` is the
    /// time `phase_ns + k * 0.2 s`. The features are defined the same way on any grid; a server
    /// gives its streams different phases so that their steps (and the network runs they
    /// trigger) do not all fall on the same frame time.
    pub fn with_phase(frame_period_ns: u64, phase_ns: u64) -> Self {
        Self {
            features: OnlineFeatures::new(),
            phase_ns: phase_ns % STEP_NS,
            previous_ns: None,
            previous: Vec::new(),
            now: Vec::new(),
            scene: Vec::new(),
            max_gap_ns: frame_period_ns.saturating_mul(3) / 2,
        }
    }

    /// The phase of a stream's grid that spreads the streams of one server over the 0.2 s of a
    /// step: 0 for stream 0, and a golden-ratio sequence for the others, so any number of
    /// consecutive stream ids lands evenly spread.
    pub fn phase_of_stream(stream_id: u32) -> u64 {
        // Fractional parts of k / phi, scaled to the step.
        let fraction = u64::from(stream_id).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32;
        (fraction * STEP_NS) >> 32
    }

    /// Room for frames of `agents` agents (see [`OnlineFeatures::with_capacity`]), so that the
    /// cache does not grow while serving them.
    pub fn with_capacity(mut self, agents: usize) -> Self {
        self.features = OnlineFeatures::with_capacity(agents);
        for buffer in [&mut self.previous, &mut self.now, &mut self.scene] {
            buffer.reserve(agents);
        }
        self
    }

    /// The 5 Hz cache.
    pub fn features(&self) -> &OnlineFeatures {
        &self.features
    }

    /// The last step's work again, changing nothing ([`OnlineFeatures::rehearse`]).
    pub fn rehearse(&mut self) {
        self.features.rehearse();
    }

    /// Whether a frame at `t_ns` (as [`StreamFeatures::observe`] takes it) reaches a 5 Hz step
    /// after the last frame's, and so will compute a step unless it is refused or comes after
    /// too long a gap: what a server checks first, to wake the helper that the step's measures
    /// will use (`helper::wake_shared`).
    pub fn reaches_step(&self, t_ns: u64) -> bool {
        let t_ns = t_ns.saturating_sub(self.phase_ns);
        self.previous_ns.is_none_or(|p| t_ns > p) && !self.steps_until(t_ns).is_empty()
    }

    /// The steps from the last frame's (exclusive, or from the first step at or after `t_ns`
    /// for the first frame) up to `t_ns` on the stream's grid (inclusive).
    fn steps_until(&self, t_ns: u64) -> std::ops::RangeInclusive<u64> {
        let first = match self.previous_ns {
            Some(t_prev) => t_prev / STEP_NS + 1,
            None => t_ns.div_ceil(STEP_NS),
        };
        first..=t_ns / STEP_NS
    }

    /// Adds the frame measured at `t_ns` (nanoseconds on any fixed time base, the frame
    /// timestamps of the wire for example: integers, so grid times are exact at any epoch);
    /// returns how many 5 Hz steps it completed. Step `k` is the time `phase + k * 0.2 s`.
    ///
    /// # Errors
    /// [`FeatureError::TimeBackwards`] when `t_ns` is not after the previous frame's time (the
    /// steps of the error are in milliseconds), [`FeatureError::NonFinite`] for a NaN or infinite
    /// state; the cache is unchanged then.
    pub fn observe(&mut self, t_ns: u64, agents: &[(u32, State)]) -> Result<usize, FeatureError> {
        // On the stream's own grid: its phase is time zero.
        let t_ns = t_ns.saturating_sub(self.phase_ns);
        if let Some(t_prev) = self.previous_ns.filter(|&p| t_ns <= p) {
            let ms = |ns: u64| (ns / 1_000_000) as i64;
            let phase = self.phase_ns;
            return Err(FeatureError::TimeBackwards { previous: ms(t_prev + phase), got: ms(t_ns + phase) });
        }
        for (id, s) in agents {
            super::safety::check_finite(*id, s)?;
        }
        self.now.clear();
        self.now.extend_from_slice(agents);
        // Ids are unique in a frame: an unstable sort (which needs no buffer) orders them the same.
        self.now.sort_unstable_by_key(|(id, _)| *id);
        let mut steps = 0;
        for k in self.steps_until(t_ns) {
            let t = k * STEP_NS;
            if t == t_ns {
                self.features.observe(k as i64, &self.now)?;
                steps += 1;
                continue;
            }
            let Some(t_prev) = self.previous_ns else { continue };
            if t_ns - t_prev > self.max_gap_ns {
                continue;
            }
            let w = ((t - t_prev) as f64 / (t_ns - t_prev) as f64) as f32;
            let now = &self.now;
            self.scene.clear();
            self.scene.extend(self.previous.iter().filter_map(|(id, b)| {
                let after = &now[now.binary_search_by_key(id, |(j, _)| *j).ok()?].1;
                Some((*id, b.lerp(after, w)))
            }));
            self.features.observe(k as i64, &self.scene)?;
            steps += 1;
        }
        self.previous_ns = Some(t_ns);
        std::mem::swap(&mut self.previous, &mut self.now);
        Ok(steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(t: f32) -> Vec<(u32, State)> {
        vec![
            (1, State { s: 20.0 * t, v_s: 20.0, ..State::default() }),
            (2, State { s: 20.0 * t + 15.0, v_s: 20.0, ..State::default() }),
        ]
    }

    /// A stream on a grid shifted by `p` sees, for frames shifted by `p`, exactly what stream 0
    /// sees: the same steps, the same windows.
    #[test]
    fn a_phase_shifts_the_grid_and_nothing_else() {
        let phase = StreamFeatures::phase_of_stream(5);
        assert!(phase > 0 && phase < STEP_NS);
        let (mut plain, mut shifted) =
            (StreamFeatures::new(100_000_000), StreamFeatures::with_phase(100_000_000, phase));
        for k in 0..40u64 {
            let t = 1_000_000_000 + k * 100_000_000 + 37_000;
            let a = plain.observe(t, &car(k as f32 * 0.1)).unwrap();
            let b = shifted.observe(t + phase, &car(k as f32 * 0.1)).unwrap();
            assert_eq!(a, b, "frame {k}");
        }
        assert_eq!(plain.features().last_step(), shifted.features().last_step());
        assert_eq!(plain.features().window(1).unwrap(), shifted.features().window(1).unwrap());
    }

    /// A frame reaches a step exactly when observing it completes one (at 10 Hz, every other
    /// frame; on a shifted grid, the frames after its steps).
    #[test]
    fn a_frame_reaches_a_step_when_it_completes_one() {
        for phase in [0, StreamFeatures::phase_of_stream(3)] {
            let mut stream = StreamFeatures::with_phase(100_000_000, phase);
            let mut reached = 0;
            for k in 0..40u64 {
                let t = 1_000_000_000 + k * 100_000_000 + 37_000;
                let expected = stream.reaches_step(t);
                let steps = stream.observe(t, &car(k as f32 * 0.1)).unwrap();
                assert_eq!(expected, steps > 0, "phase {phase}, frame {k}");
                reached += usize::from(expected);
                assert!(!stream.reaches_step(t), "a frame's own time again reaches nothing");
            }
            assert!((19..=20).contains(&reached), "phase {phase}: {reached}");
        }
    }

    /// Sixteen consecutive stream ids spread over the step: no two phases closer than 5 ms.
    #[test]
    fn consecutive_streams_get_spread_phases() {
        let mut phases: Vec<u64> = (0..16).map(StreamFeatures::phase_of_stream).collect();
        assert_eq!(phases[0], 0);
        phases.sort_unstable();
        let closest = phases.windows(2).map(|w| w[1] - w[0]).min().unwrap();
        assert!(closest >= 5_000_000, "{phases:?}");
    }
}
