//! Send-on-arrival pacing, the one mechanism every rate-limited sink uses (VMC, the web `/tf` feed, Rokoko,
//! VRChat): a pose goes out the moment it arrives if the sink's rate allows it; otherwise the newest waiting pose
//! goes out the moment the rate allows. There is no ticker, so no tick phase to wait for.
//!
//! **Rule:** sends keep to a fixed grid, one period apart from the first send: at most one send in each grid
//! interval. A pose goes at once if its interval has had no send yet (so a pose after a quiet time leaves at once);
//! otherwise the newest waiting pose goes at the start of the next interval. Never more than k + 1 sends in any k
//! periods, so the long-run rate never exceeds the configured one. A pose late within its own interval (a
//! scheduling hiccup) does not shift the grid, so the poses after it do not wait; with poses at 240 Hz and a 60 Hz
//! sink, a sent pose waits less than one source period (a fixed offset, set by the grid's phase), not one sink
//! period. Known limit: with the sink rate equal to the source's, a pose late into the next interval makes the
//! following poses wait until an interval goes unused (two poses superseded into one send).

use crossbeam_channel::{Receiver, RecvTimeoutError, TryRecvError};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The longest a sink blocks without looking at its stop flag.
pub const STOP_POLL: Duration = Duration::from_millis(50);

/// When a rate-limited sink may send next. Pure: it reads no clock, the caller passes `now`.
#[derive(Debug, Clone)]
pub struct Pacer {
    period: Duration,
    /// None until the first send: the first pose always goes at once.
    next: Option<Instant>,
}

impl Pacer {
    /// A pacer for at most `rate_hz` sends a second (a rate that is not positive and finite paces nothing).
    pub fn new(rate_hz: f32) -> Self {
        let period = if rate_hz.is_finite() && rate_hz > 0.0 {
            Duration::from_secs_f64(1.0 / f64::from(rate_hz))
        } else {
            Duration::ZERO
        };
        Pacer { period, next: None }
    }

    pub fn period(&self) -> Duration {
        self.period
    }

    /// With a pose in hand at `now`: `None` when it may go now (the send is recorded: call this only when you
    /// then send), else how long to wait before asking again.
    pub fn admit(&mut self, now: Instant) -> Option<Duration> {
        match self.next {
            Some(next) if now < next => Some(next - now),
            next => {
                // The start of the grid interval after the one `now` is in.
                self.next = Some(match next {
                    Some(n) if !self.period.is_zero() => {
                        let p = self.period.as_nanos();
                        let k = (now - n).as_nanos() / p + 1;
                        n + Duration::from_nanos(u64::try_from(k * p).unwrap_or(u64::MAX))
                    }
                    _ => now + self.period,
                });
                None
            }
        }
    }
}

/// What a paced sink's queue gives, with the clock it is read by (a real queue, or a simulated one in tests).
pub trait Inbox<T> {
    fn now(&self) -> Instant;
    fn recv_timeout(&mut self, wait: Duration) -> Result<T, RecvTimeoutError>;
    fn try_recv(&mut self) -> Result<T, TryRecvError>;
}

impl<T> Inbox<T> for &Receiver<T> {
    fn now(&self) -> Instant {
        Instant::now()
    }
    fn recv_timeout(&mut self, wait: Duration) -> Result<T, RecvTimeoutError> {
        Receiver::recv_timeout(self, wait)
    }
    fn try_recv(&mut self) -> Result<T, TryRecvError> {
        Receiver::try_recv(self)
    }
}

/// One wait of a paced sink.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Paced<T> {
    /// Send this now (the newest pose; `superseded` older ones were replaced while it waited).
    Send { item: T, superseded: u64 },
    /// Nothing came within the idle wait (or `stop` was set): check `stop`, do other work, call again.
    Idle,
    /// The queue is closed and empty.
    Closed,
}

/// Blocks until a pose may be sent: the first one to arrive goes at once if `pacer` allows it, otherwise the
/// newest one to have arrived goes when it does. With nothing in hand, returns [`Paced::Idle`] after `idle` (at
/// most [`STOP_POLL`]), so the caller sees `stop` and can do other periodic work; a pose held when `stop` is set
/// is dropped (the sink is closing), one held when the queue closes is sent.
pub fn recv_paced<T>(
    inbox: &mut impl Inbox<T>,
    pacer: &mut Pacer,
    stop: &AtomicBool,
    idle: Duration,
) -> Paced<T> {
    let mut held: Option<T> = None;
    let mut superseded = 0;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Paced::Idle;
        }
        let wait = match held {
            None => idle.min(STOP_POLL),
            Some(_) => match pacer.admit(inbox.now()) {
                None => {
                    let item = held.take().expect("held");
                    return Paced::Send { item, superseded };
                }
                Some(w) => w.min(STOP_POLL),
            },
        };
        match inbox.recv_timeout(wait) {
            Ok(mut p) => {
                // Whatever queued behind it is newer still.
                while let Ok(q) = inbox.try_recv() {
                    superseded += 1;
                    p = q;
                }
                if held.replace(p).is_some() {
                    superseded += 1;
                }
            }
            Err(RecvTimeoutError::Timeout) if held.is_none() => return Paced::Idle,
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                return match held.take() {
                    Some(item) => Paced::Send { item, superseded },
                    None => Paced::Closed,
                }
            }
        }
    }
}

/// Runs a paced sink until its queue closes or `stop` is set: each pose `recv_paced` admits goes to `send`
/// (true: delivered whole, counted in `sent`); poses replaced while waiting are counted in `superseded`.
pub fn run_paced<T>(
    rate_hz: f32,
    rx: &Receiver<T>,
    stop: &AtomicBool,
    stats: &super::SinkStats,
    mut send: impl FnMut(&T) -> bool,
) {
    let mut pacer = Pacer::new(rate_hz);
    let mut inbox = rx;
    while !stop.load(Ordering::Relaxed) {
        match recv_paced(&mut inbox, &mut pacer, stop, STOP_POLL) {
            Paced::Send { item, superseded } => {
                stats.superseded.fetch_add(superseded, Ordering::Relaxed);
                if send(&item) {
                    stats.sent.fetch_add(1, Ordering::Relaxed);
                }
            }
            Paced::Idle => {}
            Paced::Closed => break,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A queue on a simulated clock: poses (their index) arrive at set offsets; waiting advances the clock.
    struct Sim {
        t0: Instant,
        now: Duration,
        arrivals: Vec<Duration>,
        next: usize,
    }

    impl Inbox<usize> for Sim {
        fn now(&self) -> Instant {
            self.t0 + self.now
        }
        fn recv_timeout(&mut self, wait: Duration) -> Result<usize, RecvTimeoutError> {
            match self.arrivals.get(self.next) {
                Some(&a) if a <= self.now + wait => {
                    self.now = self.now.max(a);
                    self.next += 1;
                    Ok(self.next - 1)
                }
                _ => {
                    self.now += wait;
                    Err(RecvTimeoutError::Timeout)
                }
            }
        }
        fn try_recv(&mut self) -> Result<usize, TryRecvError> {
            match self.arrivals.get(self.next) {
                Some(&a) if a <= self.now => {
                    self.next += 1;
                    Ok(self.next - 1)
                }
                _ => Err(TryRecvError::Empty),
            }
        }
    }

    /// (time sent, index of the pose sent, poses superseded) for poses arriving at `arrivals` into a sink at `rate_hz`.
    fn simulate(rate_hz: f32, arrivals: &[Duration]) -> Vec<(Duration, usize, u64)> {
        let mut sim = Sim {
            t0: Instant::now(),
            now: Duration::ZERO,
            arrivals: arrivals.to_vec(),
            next: 0,
        };
        let end = arrivals.last().copied().unwrap_or_default() + Duration::from_secs(1);
        let (mut pacer, stop) = (Pacer::new(rate_hz), AtomicBool::new(false));
        let mut sent = Vec::new();
        while sim.now < end {
            if let Paced::Send { item, superseded } =
                recv_paced(&mut sim, &mut pacer, &stop, STOP_POLL)
            {
                sent.push((sim.now, item, superseded));
            }
        }
        sent
    }

    fn ms(v: f64) -> Duration {
        Duration::from_secs_f64(v / 1000.0)
    }

    /// (sink Hz, arrivals in ms, expected sends as (ms, pose index)).
    type Case = (f32, &'static [f64], &'static [(f64, usize)]);

    #[test]
    fn poses_go_on_arrival_when_the_rate_allows_else_the_newest_when_it_does() {
        let cases: &[Case] = &[
            // Each pose after a quiet time goes at once.
            (
                60.0,
                &[0.0, 100.0, 250.5],
                &[(0.0, 0), (100.0, 1), (250.5, 2)],
            ),
            // A burst: the first at once, then only the newest, at the next grid time.
            (100.0, &[0.0, 1.0, 2.0, 3.0], &[(0.0, 0), (10.0, 3)]),
            (
                100.0,
                &[0.0, 1.0, 2.0, 3.0, 10.5, 11.0, 12.0],
                &[(0.0, 0), (10.0, 3), (20.0, 6)],
            ),
            // Slower than the rate: every pose at its arrival.
            (
                1000.0,
                &[0.0, 4.0, 8.5, 12.0],
                &[(0.0, 0), (4.0, 1), (8.5, 2), (12.0, 3)],
            ),
            // A late pose (two come at once after a hiccup): the second waits for the next grid time, the ones
            // after it do not wait.
            (
                1000.0,
                &[0.0, 1.0, 2.0, 3.3, 3.31, 5.0, 6.0, 7.0],
                &[
                    (0.0, 0),
                    (1.0, 1),
                    (2.0, 2),
                    (3.3, 3),
                    (4.0, 4),
                    (5.0, 5),
                    (6.0, 6),
                    (7.0, 7),
                ],
            ),
            // Poses faster than the rate: the newest goes at each grid time, not at a tick's.
            (
                50.0,
                &[0.0, 5.0, 10.0, 30.0, 45.0],
                &[(0.0, 0), (20.0, 2), (40.0, 3), (60.0, 4)],
            ),
        ];
        for (rate, arrivals, want) in cases {
            let arr: Vec<Duration> = arrivals.iter().map(|&a| ms(a)).collect();
            let got: Vec<(f64, usize)> = simulate(*rate, &arr)
                .iter()
                .map(|&(t, i, _)| ((t.as_secs_f64() * 1e6).round() / 1e3, i))
                .collect();
            assert_eq!(&got, want, "{rate} Hz, arrivals {arrivals:?}");
        }
    }

    #[test]
    fn superseded_poses_are_counted() {
        let sent = simulate(100.0, &[0.0, 1.0, 2.0, 3.0, 4.0].map(ms));
        assert_eq!(sent.iter().map(|s| s.2).sum::<u64>(), 3);
    }

    /// Poses at `src_hz` with a deterministic jitter of up to ±`jitter_ms`, for `seconds`.
    fn stream(src_hz: f64, jitter_ms: f64, seconds: f64) -> Vec<Duration> {
        let n = (src_hz * seconds) as usize;
        let mut x = 0x2545_f491_u32;
        (0..n)
            .map(|i| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                let j = (f64::from(x) / f64::from(u32::MAX) * 2.0 - 1.0) * jitter_ms;
                ms(1000.0 * i as f64 / src_hz + jitter_ms + j)
            })
            .collect()
    }

    #[test]
    fn the_rate_is_never_exceeded_and_a_sent_pose_waits_about_one_source_period() {
        // (source Hz, jitter ms, sink Hz).
        for &(src, jitter, rate) in &[
            (240.0, 0.0, 60.0),
            (240.0, 0.5, 60.0),
            (1000.0, 0.3, 60.0),
            (1000.0, 0.3, 120.0),
            (1000.0, 0.2, 1000.0),
            (240.0, 1.0, 1000.0),
            (90.0, 2.0, 60.0),
        ] {
            let arr = stream(src, jitter, 10.0);
            let sent = simulate(rate as f32, &arr);
            let period = 1.0 / rate;
            let times: Vec<f64> = sent.iter().map(|s| s.0.as_secs_f64()).collect();
            // Never more than k + 1 sends in any k periods (k = 1, 10, the whole run).
            for k in [1usize, 10] {
                for w in times.windows(k + 2) {
                    assert!(
                        w[k + 1] - w[0] >= k as f64 * period - 1e-6,
                        "{src} Hz → {rate} Hz: {} sends within {k} periods",
                        k + 2
                    );
                }
            }
            let span = arr.last().unwrap().as_secs_f64();
            assert!(
                sent.len() as f64 <= span / period + 2.0,
                "{src} → {rate} Hz: {} sends",
                sent.len()
            );
            // Not much fewer either: a source faster than the sink fills (nearly) every period.
            let expect = (span * rate.min(src)) as usize;
            assert!(
                sent.len() + expect / 20 + 2 >= expect,
                "{src} → {rate} Hz: {} sends of {expect}",
                sent.len()
            );
            // The wait a sent pose adds: on average within one source period, never beyond one sink period.
            let waits: Vec<f64> = sent
                .iter()
                .map(|&(t, i, _)| (t - arr[i]).as_secs_f64())
                .collect();
            let mean = waits.iter().sum::<f64>() / waits.len() as f64;
            let max = waits.iter().copied().fold(0.0, f64::max);
            assert!(
                mean <= 1.0 / src,
                "{src} → {rate} Hz: mean wait {:.3} ms",
                mean * 1e3
            );
            assert!(
                max <= period + 1e-6,
                "{src} → {rate} Hz: max wait {:.3} ms",
                max * 1e3
            );
        }
    }

    #[test]
    fn the_newest_pose_is_the_one_sent() {
        let arr = stream(1000.0, 0.3, 2.0);
        for (t, i, _) in simulate(60.0, &arr) {
            // No pose newer than the one sent had arrived by the send.
            assert!(
                arr.get(i + 1).is_none_or(|&a| a > t),
                "pose {i} sent at {t:?}"
            );
        }
    }
}
