//! The once-a-second status line of a live capture: rate, counters, latency and calibration state.
//!
//! Latency is the host receive time of a sample minus its suit time mapped to the host clock with the driver's
//! latest `ClockOffset`; the line shows its median and maximum over the last interval. Samples are noted without
//! allocating (a preallocated buffer, full buffers stop collecting until the next line).

use std::time::{Duration, Instant};

/// Latency values kept per status interval (4 s at 1000 Hz).
const MAX_LATENCIES: usize = 4096;

/// What the line shows besides rate and latency.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Counters {
    pub samples: u64,
    pub poses: u64,
    pub decode_errors: u64,
    pub lost: u64,
    pub recorder_drops: u64,
}

/// Per-interval state.
pub(crate) struct Status {
    start: Instant,
    last: Instant,
    interval: Duration,
    last_samples: u64,
    /// Suit µs minus host µs, from the latest PING/PONG.
    offset_us: Option<i64>,
    latencies_ms: Vec<f32>,
    /// The figures of the last line.
    pub figures: Interval,
}

/// One interval's figures (for the live feed).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Interval {
    pub elapsed_s: f64,
    /// The interval's length, s (what every rate of it is counted over).
    pub dt_s: f64,
    pub rate_hz: f64,
    pub latency_p50_ms: Option<f32>,
    pub latency_max_ms: Option<f32>,
}

impl Status {
    pub(super) fn new(interval: Duration) -> Self {
        let now = Instant::now();
        Status {
            start: now,
            last: now,
            interval,
            last_samples: 0,
            offset_us: None,
            latencies_ms: Vec::with_capacity(MAX_LATENCIES),
            figures: Interval::default(),
        }
    }

    pub(super) fn set_offset(&mut self, offset_us: i64) {
        self.offset_us = Some(offset_us);
    }

    /// Forgets the offset (the suit's clock restarted).
    pub(super) fn clear_offset(&mut self) {
        self.offset_us = None;
    }

    /// The host time (ns since the UNIX epoch) of a suit time, once the clock offset is known.
    pub(super) fn host_ns(&self, t_us: u64) -> Option<u64> {
        self.offset_us
            .map(|o| (t_us as i64 - o).max(0) as u64 * 1000)
    }

    /// Notes one sample's latency.
    pub(super) fn on_sample(&mut self, rx_ns: u64, t_us: u64) {
        if let Some(host_ns) = self.host_ns(t_us) {
            if self.latencies_ms.len() < self.latencies_ms.capacity() {
                self.latencies_ms
                    .push((rx_ns as f64 - host_ns as f64) as f32 * 1e-6);
            }
        }
    }

    pub(super) fn due(&self, now: Instant) -> bool {
        now.saturating_duration_since(self.last) >= self.interval
    }

    /// Formats the line for the interval that ends now and starts the next one.
    pub(super) fn line(&mut self, now: Instant, c: &Counters, state: &str) -> String {
        let dt = now
            .saturating_duration_since(self.last)
            .as_secs_f64()
            .max(1e-6);
        let rate = c.samples.saturating_sub(self.last_samples) as f64 / dt;
        self.last = now;
        self.last_samples = c.samples;
        let (latency, p50, max) = if self.latencies_ms.is_empty() {
            ("-".to_string(), None, None)
        } else {
            let l = &mut self.latencies_ms;
            l.sort_unstable_by(f32::total_cmp);
            let (p50, max) = (l[l.len() / 2], l[l.len() - 1]);
            (
                format!("p50 {p50:.1} max {max:.1} ms"),
                Some(p50),
                Some(max),
            )
        };
        self.latencies_ms.clear();
        self.figures = Interval {
            elapsed_s: now.saturating_duration_since(self.start).as_secs_f64(),
            dt_s: dt,
            rate_hz: rate,
            latency_p50_ms: p50,
            latency_max_ms: max,
        };
        format!(
            "[{:6.1} s] {:4.0} Hz | poses {} | decode errors {} | lost {} | latency {} | {} | recorder drops {}",
            now.saturating_duration_since(self.start).as_secs_f64(),
            rate,
            c.poses,
            c.decode_errors,
            c.lost,
            latency,
            state,
            c.recorder_drops
        )
    }
}
