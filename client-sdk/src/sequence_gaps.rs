//! [`SequenceGaps`]: the sets a subscriber never saw, counted from each stream's sequence numbers.

use std::collections::HashMap;

/// Per stream, the sequence of the last set seen; a jump forward is that many sets missed, a step
/// back is a restarted stream (counting starts again from it).
#[derive(Debug, Default)]
pub(crate) struct SequenceGaps {
    last: HashMap<u32, u64>,
    missed: u64,
}

impl SequenceGaps {
    /// Records a set of `stream` with `sequence`.
    pub(crate) fn saw(&mut self, stream: u32, sequence: u64) {
        if let Some(gap) = self.last.insert(stream, sequence).and_then(|p| sequence.checked_sub(p + 1)) {
            self.missed += gap;
        }
    }

    /// Sets missed so far.
    pub(crate) fn missed(&self) -> u64 {
        self.missed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_per_stream_and_a_restart_is_no_loss() {
        let mut gaps = SequenceGaps::default();
        for (stream, sequence) in [(0, 0), (0, 1), (0, 4), (1, 10), (1, 12), (0, 0), (0, 2)] {
            gaps.saw(stream, sequence);
        }
        assert_eq!(gaps.missed(), 2 + 1 + 1);
    }
}
