//! Scheduling of the calling thread (Linux `sched_setattr(2)`), so the threads on a sample's path run first on a
//! machine with few cores.
//!
//! Two classes. [`ThreadClass::Latency`]: the normal policy at the thread's nice, with a short EEVDF slice
//! ([`LATENCY_SLICE`], the kernel's minimum; Linux ≥ 6.12), so its wake-up preempts a thread that has run longer
//! instead of waiting out that thread's default slice (about 1.4 ms on two cores). [`ThreadClass::Background`]:
//! `SCHED_BATCH` at [`BACKGROUND_NICE`] above the thread's nice, so its wake-ups never preempt and it gets the CPU
//! the others leave, with the *longest* slice ([`BACKGROUND_SLICE`], the kernel's maximum). A wake-up with a
//! shorter slice than the running thread's preempts it, and a slice reaches up to the thread's task group (the
//! group's entity takes the shortest slice queued in it). The kernel worker that hands a tty's bytes on to our
//! reader sits outside our group, with the default slice: behind a recorder with a short slice it waited for the
//! next tick (up to 4 ms at 250 Hz; 0.47 ms on average in 758 waits over 0.3 ms in one 15 s run at 1 kHz), behind
//! one with the longest slice it preempts on waking (in a run of the same kind, 122 such waits and 32 ms behind the
//! recorder in all, against 357 ms). Both only lower what the thread may claim, so an unprivileged process may set
//! them on its own threads; a thread on a real-time policy is left as it is. Elsewhere than Linux, or where the
//! kernel refuses, [`apply`] returns the error and changes nothing: the caller goes on with the defaults.

use std::time::Duration;

/// The slice a [`ThreadClass::Latency`] thread asks for (the kernel clamps requests to 0.1–100 ms).
pub const LATENCY_SLICE: Duration = Duration::from_micros(100);
/// The slice a [`ThreadClass::Background`] thread asks for: the longest the kernel grants, so every wake-up with a
/// default or shorter slice preempts it.
pub const BACKGROUND_SLICE: Duration = Duration::from_millis(100);
/// How much nicer a [`ThreadClass::Background`] thread is than the thread that starts it (capped at 19).
pub const BACKGROUND_NICE: i32 = 5;

/// What a caller that goes on with the defaults says (once) before the error.
pub const NOTE: &str = "note: thread scheduling left at the defaults";

/// What a thread is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThreadClass {
    /// Woken per sample and short each time (capture, gloves, live sinks).
    Latency,
    /// Bulk work whose output may wait (the recorder's encoding and compression).
    Background,
}

/// A thread's scheduling policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    /// `SCHED_OTHER` (EEVDF).
    Normal,
    /// `SCHED_BATCH`.
    Batch,
    /// `SCHED_IDLE`.
    Idle,
    /// Any other (real-time or deadline), by its number.
    Other(u32),
}

/// A thread's scheduling as the kernel reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThreadSched {
    /// Its policy.
    pub policy: Policy,
    /// Its nice value (-20..=19).
    pub nice: i32,
    /// Its EEVDF slice in ns (0 where the kernel does not report one).
    pub slice_ns: u64,
}

/// Why the scheduling could not be read or set.
#[derive(Debug, thiserror::Error)]
pub enum SchedError {
    /// The system call failed.
    #[error("{call}: {source}")]
    Os {
        /// `sched_getattr` or `sched_setattr`.
        call: &'static str,
        /// The error it returned.
        source: std::io::Error,
    },
    /// The thread runs a real-time or deadline policy, which is left alone.
    #[error("the thread runs scheduling policy {0}, left as it is")]
    NotFair(u32),
    /// Not on this platform.
    #[error("thread scheduling classes need Linux")]
    Unsupported,
}

/// Sets `class` on the calling thread; returns the scheduling now in force.
pub fn apply(class: ThreadClass) -> Result<ThreadSched, SchedError> {
    let now = current()?;
    let (policy, nice, slice_ns) = match (now.policy, class) {
        (Policy::Other(p), _) => return Err(SchedError::NotFair(p)),
        (_, ThreadClass::Latency) => (
            // An idle or batch thread stays so (going back would raise its claim, which needs a privilege).
            now.policy,
            now.nice,
            LATENCY_SLICE.as_nanos() as u64,
        ),
        (_, ThreadClass::Background) => {
            let policy = match now.policy {
                Policy::Idle => Policy::Idle,
                _ => Policy::Batch,
            };
            (
                policy,
                (now.nice + BACKGROUND_NICE).min(19),
                BACKGROUND_SLICE.as_nanos() as u64,
            )
        }
    };
    imp::set(policy, nice, slice_ns)?;
    current()
}

/// As [`apply`], for threads that go on whatever happens: `note` is called with the process's first failure
/// only (to say it once), later ones are ignored.
pub fn apply_or_note(class: ThreadClass, note: impl FnOnce(&SchedError)) {
    static NOTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if let Err(e) = apply(class) {
        if !NOTED.swap(true, std::sync::atomic::Ordering::Relaxed) {
            note(&e);
        }
    }
}

/// The calling thread's scheduling.
pub fn current() -> Result<ThreadSched, SchedError> {
    imp::get()
}

#[cfg(target_os = "linux")]
mod imp {
    use super::{Policy, SchedError, ThreadSched};

    /// `struct sched_attr` of `sched_setattr(2)` (its first version, 48 bytes; the kernel accepts it as is).
    #[repr(C)]
    #[derive(Default)]
    struct SchedAttr {
        size: u32,
        policy: u32,
        flags: u64,
        nice: i32,
        priority: u32,
        runtime: u64,
        deadline: u64,
        period: u64,
    }

    const SCHED_OTHER: u32 = 0;
    const SCHED_BATCH: u32 = 3;
    const SCHED_IDLE: u32 = 5;

    pub(super) fn get() -> Result<ThreadSched, SchedError> {
        let mut attr = SchedAttr::default();
        let size = std::mem::size_of::<SchedAttr>() as u32;
        // SAFETY: `attr` is a live, writable `sched_attr` of `size` bytes; pid 0 is the calling thread.
        let r = unsafe {
            libc::syscall(
                libc::SYS_sched_getattr,
                0,
                &mut attr as *mut SchedAttr,
                size,
                0,
            )
        };
        if r != 0 {
            return Err(SchedError::Os {
                call: "sched_getattr",
                source: std::io::Error::last_os_error(),
            });
        }
        let policy = match attr.policy {
            SCHED_OTHER => Policy::Normal,
            SCHED_BATCH => Policy::Batch,
            SCHED_IDLE => Policy::Idle,
            p => Policy::Other(p),
        };
        Ok(ThreadSched {
            policy,
            nice: attr.nice,
            slice_ns: attr.runtime,
        })
    }

    pub(super) fn set(policy: Policy, nice: i32, slice_ns: u64) -> Result<(), SchedError> {
        let policy = match policy {
            Policy::Normal => SCHED_OTHER,
            Policy::Batch => SCHED_BATCH,
            Policy::Idle => SCHED_IDLE,
            Policy::Other(p) => return Err(SchedError::NotFair(p)),
        };
        let attr = SchedAttr {
            size: std::mem::size_of::<SchedAttr>() as u32,
            policy,
            nice,
            runtime: slice_ns,
            ..SchedAttr::default()
        };
        // SAFETY: `attr` is a valid `sched_attr` whose `size` field is its size; pid 0 is the calling thread.
        let r = unsafe { libc::syscall(libc::SYS_sched_setattr, 0, &attr as *const SchedAttr, 0) };
        if r != 0 {
            return Err(SchedError::Os {
                call: "sched_setattr",
                source: std::io::Error::last_os_error(),
            });
        }
        Ok(())
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use super::{Policy, SchedError, ThreadSched};

    pub(super) fn get() -> Result<ThreadSched, SchedError> {
        Err(SchedError::Unsupported)
    }

    pub(super) fn set(_: Policy, _: i32, _: u64) -> Result<(), SchedError> {
        Err(SchedError::Unsupported)
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// The fields `policy`, `prio` and `se.slice` of `/proc/thread-self/sched`, as the kernel shows them.
    fn proc_sched() -> (u32, i32, u64) {
        let text = std::fs::read_to_string("/proc/thread-self/sched").unwrap();
        let field = |name: &str| {
            text.lines()
                .find(|l| l.split_whitespace().next() == Some(name))
                .and_then(|l| l.rsplit(':').next())
                .map(|v| v.trim().to_string())
        };
        (
            field("policy").unwrap().parse().unwrap(),
            field("prio").unwrap().parse().unwrap(),
            field("se.slice").map_or(0, |v| v.parse().unwrap()),
        )
    }

    #[test]
    fn latency_class_sets_a_short_slice_and_keeps_policy_and_nice() {
        std::thread::spawn(|| {
            let before = current().unwrap();
            let after = apply(ThreadClass::Latency).unwrap();
            assert_eq!(after.policy, before.policy);
            assert_eq!(after.nice, before.nice);
            assert_eq!(after.slice_ns, LATENCY_SLICE.as_nanos() as u64);
            let (policy, prio, slice) = proc_sched();
            assert_eq!(policy, 0, "SCHED_OTHER");
            assert_eq!(prio, 120 + before.nice);
            assert_eq!(slice, LATENCY_SLICE.as_nanos() as u64);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn background_class_is_batch_nicer_and_has_the_longest_slice() {
        std::thread::spawn(|| {
            let before = current().unwrap();
            let after = apply(ThreadClass::Background).unwrap();
            assert_eq!(after.policy, Policy::Batch);
            assert_eq!(after.nice, (before.nice + BACKGROUND_NICE).min(19));
            assert_eq!(after.slice_ns, BACKGROUND_SLICE.as_nanos() as u64);
            let (policy, prio, slice) = proc_sched();
            assert_eq!(policy, 3, "SCHED_BATCH");
            assert_eq!(prio, 120 + after.nice);
            assert_eq!(slice, BACKGROUND_SLICE.as_nanos() as u64);
            // Only this thread changed: a thread started before keeps its class.
        })
        .join()
        .unwrap();
        let (policy, _, _) = proc_sched();
        assert_ne!(policy, 3, "the test thread itself is not batch");
    }
}
