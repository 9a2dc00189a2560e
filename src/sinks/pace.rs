//! Send-on-arrival pacing, the one mechanism every rate-limited sink uses (VMC, the web `/tf` feed, Rokoko,
//! VRChat, ROS 2): a pose goes out the moment it arrives if the sink's rate allows it; otherwise the newest waiting
//! pose goes out when the rate allows. There is no ticker, so no tick phase to wait for.
//!
//! **Rate:** a credit bucket. Credit accrues at the sink's rate and the bucket holds at most [`BURST`] = 2 sends;
//! each send takes one. So any n sends span at least n − 2 periods (at most k + 2 sends in any k periods) and the
//! long-run rate never exceeds the configured one. The spare credit is what lets a late pose (a scheduling
//! hiccup, two poses arriving together) go at once: with the source at the sink's rate, every pose goes on
//! arrival as long as its lateness stays under a period, and the ones after it do not wait.
//!
//! **Which pose, when the rate allows again:** a pose that arrives while there is credit goes at once. While
//! there is none the sink sleeps until there is, without waking on each arrival (a sink at 60 Hz wakes a few
//! times per send, not on each of a 1 kHz source's poses), and then takes the newest pose that came meanwhile
//! (the others are counted as superseded). That pose may be up to one source interval old, and a fresher one is
//! due within one source interval when the source is not slower than the sink (its measured interval, an
//! average over the last few looks at the queue, under 5/4 of the sink's period): then the held one does not
//! go; the sink waits for the next arrival and sends it (the credit waits too, and the next credit still comes
//! one period after the last, so the rate is unchanged), or, if none comes within 1.5 source intervals, sends
//! the held one. At the source's own rate this is what undoes a lag: after two late poses went back to back on
//! the burst credit, every later pose would otherwise wait for its credit by the same offset, forever; skipping
//! one held pose gives the bucket its period back. From a faster source (interval under 4/5 of the period) the
//! pose so waited for goes [`SETTLE`] (at most a quarter of the source interval) after its arrival, not on it, so
//! the work of the slower sinks, which all wait for the same arrival, starts after the capture has handed that
//! pose to the faster ones and they have sent it. At 240 Hz into 60 Hz a sent pose so waits 0.2 ms instead of
//! a fixed grid offset of up to 4.2 ms, and the receiver's view is fresher by that offset on average. From a
//! slower source the held pose goes the moment the credit is there. After a quiet time the bucket is full: the
//! first two poses go on arrival, then the rule above.

use crossbeam_channel::{Receiver, RecvTimeoutError, TryRecvError};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The longest a sink blocks without looking at its stop flag.
pub const STOP_POLL: Duration = Duration::from_millis(50);

/// Sends the credit bucket holds: the burst allowed after a quiet time, and the lateness a pose may have at a
/// sink rate equal to the source's without making the poses after it wait.
pub const BURST: u32 = 2;

/// The most a slow sink's send waits after the arrival it was waiting for (see the module doc).
pub const SETTLE: Duration = Duration::from_micros(200);

/// Weight each look at the queue keeps of the source-interval average (about the last 8 looks count).
const DECAY: f64 = 7.0 / 8.0;

/// When a rate-limited sink may send next, and how fast its source sends. Pure: it reads no clock, the caller
/// passes `now`.
#[derive(Debug, Clone)]
pub struct Pacer {
    period: Duration,
    /// The credit bucket as a virtual time: it is full at `full_at` (None: full); a send is allowed while
    /// `now >= full_at - (BURST - 1) periods`, and takes one period.
    full_at: Option<Instant>,
    /// The source interval's running average: decayed seconds looked over and poses seen in them.
    span_s: f64,
    poses: f64,
    last_look: Option<Instant>,
}

impl Pacer {
    /// A pacer for at most `rate_hz` sends a second (a rate that is not positive and finite paces nothing).
    pub fn new(rate_hz: f32) -> Self {
        let period = if rate_hz.is_finite() && rate_hz > 0.0 {
            Duration::from_secs_f64(1.0 / f64::from(rate_hz))
        } else {
            Duration::ZERO
        };
        Pacer {
            period,
            full_at: None,
            span_s: 0.0,
            poses: 0.0,
            last_look: None,
        }
    }

    pub fn period(&self) -> Duration {
        self.period
    }

    /// How long until a send is allowed (None: now).
    pub fn credit_in(&self, now: Instant) -> Option<Duration> {
        let full = self.full_at?;
        let allowed = full.checked_sub(self.period * (BURST - 1)).unwrap_or(full);
        allowed.checked_duration_since(now).filter(|d| !d.is_zero())
    }

    /// Records a send at `now` (call it only when [`credit_in`](Self::credit_in) says a send is allowed).
    pub fn sent(&mut self, now: Instant) {
        let from = self.full_at.map_or(now, |f| f.max(now));
        self.full_at = Some(from + self.period);
    }

    /// With a pose in hand at `now`: `None` when it may go now (the send is recorded: call this only when you
    /// then send), else how long until it may.
    pub fn admit(&mut self, now: Instant) -> Option<Duration> {
        let wait = self.credit_in(now);
        if wait.is_none() {
            self.sent(now);
        }
        wait
    }

    /// Records a look at the queue at `now` that found `poses` new ones (for the source interval).
    pub fn looked(&mut self, now: Instant, poses: u32) {
        if let Some(last) = self.last_look {
            self.span_s = self.span_s * DECAY + now.saturating_duration_since(last).as_secs_f64();
            self.poses = self.poses * DECAY + f64::from(poses);
        }
        self.last_look = Some(now);
    }

    /// The source's interval between poses, as measured (None before two looks found poses).
    pub fn source_interval(&self) -> Option<Duration> {
        (self.poses >= 1.0).then(|| Duration::from_secs_f64(self.span_s / self.poses))
    }

    /// How long a held pose waits for a fresher one once the rate allows: 1.5 source intervals when the source
    /// is not slower than the sink (its interval under 5/4 of the period), else zero.
    pub fn fresher_wait(&self) -> Duration {
        match self.source_interval() {
            Some(i) if i * 4 < self.period * 5 => i * 3 / 2,
            _ => Duration::ZERO,
        }
    }

    /// How long after its arrival a pose taken in the wait for a fresher one goes: when the source is faster
    /// than the sink (its interval under 4/5 of the period), a quarter of the source interval, at most
    /// [`SETTLE`]; else zero.
    pub fn settle(&self) -> Duration {
        match self.source_interval() {
            Some(i) if i * 5 < self.period * 4 => (i / 4).min(SETTLE),
            _ => Duration::ZERO,
        }
    }
}

/// What a paced sink's queue gives, with the clock it is read by (a real queue, or a simulated one in tests).
pub trait Inbox<T> {
    fn now(&self) -> Instant;
    /// Blocks until a pose arrives or `wait` passes.
    fn recv_timeout(&mut self, wait: Duration) -> Result<T, RecvTimeoutError>;
    fn try_recv(&mut self) -> Result<T, TryRecvError>;
    /// Sleeps for `wait` whatever arrives.
    fn sleep(&mut self, wait: Duration);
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
    fn sleep(&mut self, wait: Duration) {
        std::thread::sleep(wait);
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

/// Blocks until a pose may be sent, by the module's rule: one arriving while the rate allows goes at once; one
/// arriving while it does not is held (replaced by newer ones) while the sink sleeps until it does, then goes,
/// or, from a source not slower than the sink, the next arrival goes instead (waiting at most [`Pacer::fresher_wait`], and going
/// [`Pacer::settle`] after its arrival). With nothing in hand, returns [`Paced::Idle`] after `idle` (at most
/// [`STOP_POLL`]), so the caller sees `stop` and can do other periodic work; a pose held when `stop` is set is
/// dropped (the sink is closing), one held when the queue closes is sent.
pub fn recv_paced<T>(
    inbox: &mut impl Inbox<T>,
    pacer: &mut Pacer,
    stop: &AtomicBool,
    idle: Duration,
) -> Paced<T> {
    let idle_until = inbox.now() + idle.min(STOP_POLL);
    let mut held: Option<T> = None;
    // The held pose came while the rate allowed a send (so it is as fresh as any).
    let mut fresh = false;
    // Waiting for a fresher pose than the held one until then.
    let mut deadline: Option<Instant> = None;
    let mut superseded = 0;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Paced::Idle;
        }
        let now = inbox.now();
        if let Some(w) = pacer.credit_in(now) {
            // Nothing can go before then: sleep without waking on arrivals, then take the newest that came.
            let w = match held {
                Some(_) => w,
                None => w.min(idle_until.saturating_duration_since(now)),
            };
            inbox.sleep(w.min(STOP_POLL));
            fresh = false;
            match drain(inbox, &mut held, &mut superseded) {
                Ok(n) => pacer.looked(inbox.now(), n),
                Err(()) => {
                    return match held.take() {
                        Some(item) => Paced::Send { item, superseded },
                        None => Paced::Closed,
                    }
                }
            }
            if held.is_none() && inbox.now() >= idle_until {
                return Paced::Idle;
            }
            continue;
        }
        let mut wait = idle_until.saturating_duration_since(now);
        if held.is_some() {
            let until = match deadline {
                _ if fresh => now,
                Some(d) => d,
                None => *deadline.insert(now + pacer.fresher_wait()),
            };
            if now >= until {
                pacer.sent(now);
                let item = held.take().expect("held");
                return Paced::Send { item, superseded };
            }
            wait = (until - now).min(STOP_POLL);
        }
        match inbox.recv_timeout(wait) {
            Ok(p) => {
                if held.replace(p).is_some() {
                    superseded += 1;
                }
                if deadline.is_some() {
                    // The fresher pose a slow sink waited for: let the capture's hand-over to the other sinks
                    // finish before this sink's work starts.
                    inbox.sleep(pacer.settle());
                }
                // Whatever queued behind it is newer still.
                let n = drain(inbox, &mut held, &mut superseded).unwrap_or(0);
                fresh = true;
                pacer.looked(inbox.now(), n + 1);
            }
            Err(RecvTimeoutError::Timeout) => {
                pacer.looked(inbox.now(), 0);
                if held.is_none() {
                    return Paced::Idle;
                }
            }
            Err(RecvTimeoutError::Disconnected) => {
                return match held.take() {
                    Some(item) => Paced::Send { item, superseded },
                    None => Paced::Closed,
                }
            }
        }
    }
}

/// Takes every queued pose, keeping the newest in `held` (each one replaced counted in `superseded`): how many
/// came, or `Err` when the queue is closed and empty.
fn drain<T>(
    inbox: &mut impl Inbox<T>,
    held: &mut Option<T>,
    superseded: &mut u64,
) -> Result<u32, ()> {
    let mut n = 0;
    loop {
        match inbox.try_recv() {
            Ok(p) => {
                n += 1;
                if held.replace(p).is_some() {
                    *superseded += 1;
                }
            }
            Err(TryRecvError::Empty) => return Ok(n),
            Err(TryRecvError::Disconnected) => return Err(()),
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
mod tests;
