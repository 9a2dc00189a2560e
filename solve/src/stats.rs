//! Error statistics (mean, 95th percentile, maximum) of a set of samples, as the evaluation and the retarget
//! quality meter report them.

use serde::Serialize;

/// Error statistics (degrees, millimetres, ...: the unit of the samples).
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct Stats {
    pub mean: f32,
    pub p95: f32,
    pub max: f32,
}

impl Stats {
    pub fn of(mut v: Vec<f32>) -> Stats {
        if v.is_empty() {
            return Stats::default();
        }
        v.sort_by(f32::total_cmp);
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        let p95 = v[((v.len() - 1) as f32 * 0.95).round() as usize];
        Stats {
            mean,
            p95,
            max: *v.last().expect("non-empty"),
        }
    }
}

/// A set of samples waiting for its statistics: in memory (`Vec<f32>`), or elsewhere (e.g. on disk, for a
/// take of any length) as long as [`Samples::stats`] is exactly [`Stats::of`] the samples pushed.
pub trait Samples: Send + std::fmt::Debug {
    fn push(&mut self, v: f32);
    /// [`Stats::of`] the samples pushed so far.
    fn stats(&self) -> Stats;
}

impl Samples for Vec<f32> {
    fn push(&mut self, v: f32) {
        Vec::push(self, v);
    }
    fn stats(&self) -> Stats {
        Stats::of(self.clone())
    }
}
