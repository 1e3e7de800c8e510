//! Cosine annealing with warm restarts (Loshchilov & Hutter 2017), per iteration:
//! `lr = min + (max - min) * (1 + cos(pi * t / T)) / 2`, with `t` the iterations since the last
//! restart and `T` the restart period (BAT: 4 epochs, from 1e-3 to 1e-5).

/// A warm-restart cosine schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CosineRestarts {
    /// Learning rate at each restart.
    pub max: f64,
    /// Learning rate at the end of each period.
    pub min: f64,
    /// Iterations per period.
    pub period: usize,
}

impl CosineRestarts {
    /// The learning rate at iteration `iteration` (0-based).
    pub fn at(&self, iteration: usize) -> f64 {
        let t = (iteration % self.period.max(1)) as f64 / self.period.max(1) as f64;
        self.min + (self.max - self.min) * (1.0 + (std::f64::consts::PI * t).cos()) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Period 4 from 1e-3 to 1e-5: 1e-3 at 0, the midpoint 5.05e-4 at 2, back to 1e-3 at 4.
    #[test]
    fn it_falls_by_a_half_cosine_and_restarts() {
        let s = CosineRestarts { max: 1e-3, min: 1e-5, period: 4 };
        assert!((s.at(0) - 1e-3).abs() < 1e-12);
        assert!((s.at(2) - 5.05e-4).abs() < 1e-12);
        assert!(s.at(3) < s.at(2));
        assert!((s.at(4) - 1e-3).abs() < 1e-12);
    }
}
