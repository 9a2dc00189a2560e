//! Pose sinks: each consumer of live poses (the VMC sender, the web server, ...) runs on its own thread behind a bounded queue, so
//! a slow or stuck consumer never slows capture.
//!
//! **Overflow policy:** drop-oldest. [`Sinks::push`] never blocks: when a sink's queue is full, the oldest queued
//! pose is thrown away (counted in [`SinkStats::dropped`]) and the new one goes in, so a sink that catches up
//! sees the newest poses. Queue messages are `SolvedPose` values (fixed size, `Copy`) in a preallocated
//! crossbeam ring: the per-pose path allocates nothing, takes no lock and does not log. Each sink thread sends on
//! arrival, paced to its rate by [`pace::recv_paced`] (the one pacing mechanism of every sink).

pub mod body;
pub mod feed;
pub mod pace;
pub mod retarget;
pub mod rokoko;
pub mod udp;
pub mod vmc;
pub mod vrchat;
pub mod web;

use anyhow::Context;
use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use mocap_drivers::sched::{self, ThreadClass};
use mocap_solve::solver::SolvedPose;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Poses queued per sink: 0.25 s at 1000 Hz.
pub const SINK_QUEUE: usize = 256;

/// A sink's counters, written by the capture thread (`dropped`) and the sink's thread (`sent`, `errors`), read
/// atomically by anyone (the status line).
#[derive(Debug, Default)]
pub struct SinkStats {
    pub name: String,
    /// Poses queued for the sink.
    pub queued: AtomicU64,
    /// Poses thrown away because the sink's queue was full (drop-oldest).
    pub dropped: AtomicU64,
    /// Poses the sink's pacing replaced by a newer one before its rate allowed a send ([`pace`]).
    pub superseded: AtomicU64,
    /// Units the sink delivered (for VMC: frames sent whole).
    pub sent: AtomicU64,
    /// Delivery failures the sink counted and survived (for VMC: UDP send errors, `refused` ones included).
    pub errors: AtomicU64,
    /// Of `errors`, the sends refused because nothing listens at the target (VMC: ICMP port unreachable).
    pub refused: AtomicU64,
    /// Nothing listens at the sink's target: its sends keep being refused (within `udp::NO_RECEIVER_HOLD`).
    pub no_receiver: AtomicBool,
    /// Messages a slow client of the sink could not take (the web sink: each client's drop-oldest queue).
    pub lagged: AtomicU64,
}

impl SinkStats {
    /// `name sent N dropped N errors N`, for the status line; `name sent N dropped N no receiver` while nothing
    /// listens at the target (the refused sends are not shown as errors then, only the other ones).
    pub fn summary(&self) -> String {
        let lagged = self.lagged.load(Ordering::Relaxed);
        let errors = self.errors.load(Ordering::Relaxed);
        let errors = if self.no_receiver.load(Ordering::Relaxed) {
            match errors.saturating_sub(self.refused.load(Ordering::Relaxed)) {
                0 => " no receiver".to_string(),
                e => format!(" no receiver errors {e}"),
            }
        } else {
            format!(" errors {errors}")
        };
        format!(
            "{} sent {} dropped {}{}{}",
            self.name,
            self.sent.load(Ordering::Relaxed),
            self.dropped.load(Ordering::Relaxed),
            errors,
            if lagged > 0 {
                format!(" lagged {lagged}")
            } else {
                String::new()
            }
        )
    }
}

/// A consumer of poses, run on its own thread by [`Sinks`].
pub trait Sink: Send + 'static {
    fn name(&self) -> String;
    /// Runs until `rx` disconnects or `stop` is set; counts into `stats` (`sent`, `errors`).
    fn run(&mut self, rx: &Receiver<SolvedPose>, stop: &AtomicBool, stats: &SinkStats);
}

struct Lane {
    tx: Sender<SolvedPose>,
    /// The producer's handle on the same queue, to drop the oldest pose when it is full.
    oldest: Receiver<SolvedPose>,
    stats: Arc<SinkStats>,
}

/// The running sinks of one capture.
#[derive(Default)]
pub struct Sinks {
    lanes: Vec<Lane>,
    threads: Vec<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    /// What the capture shares with sinks that want more than poses (the web sink), if one runs.
    feed: Option<Arc<feed::LiveFeed>>,
}

impl Sinks {
    pub fn new() -> Self {
        Sinks::default()
    }

    /// Starts `sink` on its own thread behind a queue of `capacity` poses.
    pub fn spawn(
        &mut self,
        mut sink: impl Sink,
        capacity: usize,
    ) -> anyhow::Result<Arc<SinkStats>> {
        let (tx, rx) = bounded(capacity.max(1));
        let stats = Arc::new(SinkStats {
            name: sink.name(),
            ..SinkStats::default()
        });
        let (st, stop, oldest) = (stats.clone(), self.stop.clone(), rx.clone());
        let t = std::thread::Builder::new()
            .name(format!("mocapd-sink-{}", stats.name))
            .spawn(move || {
                // Each pose goes out on arrival: the sink's wake-up should not wait out another thread's slice.
                sched::apply_or_note(ThreadClass::Latency, |e| eprintln!("{}: {e}", sched::NOTE));
                sink.run(&rx, &stop, &st)
            })
            .with_context(|| format!("starting the {} sink", stats.name))?;
        self.threads.push(t);
        self.lanes.push(Lane {
            tx,
            oldest,
            stats: stats.clone(),
        });
        Ok(stats)
    }

    /// The live feed the capture should publish to (created on first use).
    pub fn feed_or_new(&mut self) -> Arc<feed::LiveFeed> {
        self.feed.get_or_insert_with(feed::LiveFeed::new).clone()
    }

    /// The live feed, if a sink asked for one.
    pub fn feed(&self) -> Option<Arc<feed::LiveFeed>> {
        self.feed.clone()
    }

    /// Every sink's counters.
    pub fn stats(&self) -> Vec<Arc<SinkStats>> {
        self.lanes.iter().map(|l| l.stats.clone()).collect()
    }

    /// Queues `pose` for every sink; never blocks (see the module's overflow policy).
    pub fn push(&self, pose: &SolvedPose) {
        for l in &self.lanes {
            let mut p = *pose;
            loop {
                match l.tx.try_send(p) {
                    Ok(()) => {
                        l.stats.queued.fetch_add(1, Ordering::Relaxed);
                        break;
                    }
                    Err(TrySendError::Full(back)) => {
                        p = back;
                        if l.oldest.try_recv().is_ok() {
                            l.stats.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Err(TrySendError::Disconnected(_)) => break,
                }
            }
        }
    }

    /// Stops every sink and waits for its thread.
    pub fn finish(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.lanes.clear();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests;
