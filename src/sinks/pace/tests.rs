//! The pacing rule on a simulated clock: tables of arrivals → sends, and rate, wait and wake-up properties over
//! jittered streams.

use super::*;

/// A queue on a simulated clock: poses (their index) arrive at set offsets; waiting advances the clock.
struct Sim {
    t0: Instant,
    now: Duration,
    arrivals: Vec<Duration>,
    next: usize,
    /// Times the sink's thread woke (a blocking receive or a sleep ended).
    wakes: usize,
}

impl Inbox<usize> for Sim {
    fn now(&self) -> Instant {
        self.t0 + self.now
    }
    fn recv_timeout(&mut self, wait: Duration) -> Result<usize, RecvTimeoutError> {
        self.wakes += 1;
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
    fn sleep(&mut self, wait: Duration) {
        self.wakes += 1;
        self.now += wait;
    }
}

/// What a simulated sink did: (time sent, index of the pose sent, poses superseded) per send, and its wake-ups.
struct Run {
    sent: Vec<(Duration, usize, u64)>,
    wakes: usize,
}

/// Poses arriving at `arrivals` into a sink at `rate_hz`.
fn simulate(rate_hz: f32, arrivals: &[Duration]) -> Run {
    let mut sim = Sim {
        t0: Instant::now(),
        now: Duration::ZERO,
        arrivals: arrivals.to_vec(),
        next: 0,
        wakes: 0,
    };
    let end = arrivals.last().copied().unwrap_or_default() + Duration::from_secs(1);
    let (mut pacer, stop) = (Pacer::new(rate_hz), AtomicBool::new(false));
    let mut sent = Vec::new();
    while sim.now < end {
        if let Paced::Send { item, superseded } = recv_paced(&mut sim, &mut pacer, &stop, STOP_POLL)
        {
            sent.push((sim.now, item, superseded));
        }
    }
    Run {
        sent,
        wakes: sim.wakes,
    }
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
        // A burst after a quiet time: two go on arrival (the bucket's two credits), the rest wait for the next
        // credit (one period after the first send, at 10 ms), the sink asleep meanwhile. The source is faster
        // than the sink, so when the credit comes the held pose 3 (taken after the sleep) waits for a fresher one
        // up to 1.5 source intervals. The measured interval, from the looks at 1 and 10 ms that found 1 and 2
        // poses: (1·7/8 + 9) / (7/8 + 2) ms = 3.435 ms; none comes, so pose 3 goes 5.152 ms later.
        (
            100.0,
            &[0.0, 1.0, 2.0, 3.0],
            &[(0.0, 0), (1.0, 1), (15.152, 3)],
        ),
        // A source slower than the sink: the held pose goes the moment the credit is there. Poses 1 and 2 take
        // the two credits; pose 3 waits for the credit at 50 ms (one period after pose 1's send at 40, the
        // bucket full then), the sink asleep from 41 ms. The measured interval, from the looks at 40, 41 and
        // 50 ms that found 1, 1 and 1 poses: (40·(7/8)² + 1·7/8 + 9) / ((7/8)² + 7/8 + 1) ms = 15.3 ms, over
        // 5/4 of the period. Poses 4 and 5 then go on arrival.
        (
            100.0,
            &[0.0, 40.0, 41.0, 42.0, 80.0, 120.0],
            &[
                (0.0, 0),
                (40.0, 1),
                (41.0, 2),
                (50.0, 3),
                (80.0, 4),
                (120.0, 5),
            ],
        ),
        // Slower than the rate: every pose at its arrival.
        (
            1000.0,
            &[0.0, 4.0, 8.5, 12.0],
            &[(0.0, 0), (4.0, 1), (8.5, 2), (12.0, 3)],
        ),
        // A late pose (two come at once after a hiccup) at the source's own rate: the spare credit lets both go
        // on arrival, and the ones after do not wait.
        (
            1000.0,
            &[0.0, 1.0, 2.0, 3.3, 3.31, 5.0, 6.0, 7.0],
            &[
                (0.0, 0),
                (1.0, 1),
                (2.0, 2),
                (3.3, 3),
                (3.31, 4),
                (5.0, 5),
                (6.0, 6),
                (7.0, 7),
            ],
        ),
        // At the source's rate, two late poses sent back to back on the burst credit (3 at 4.5 ms, 4 just
        // after): pose 5 has no credit before 5.5 ms, and waiting for it would make every later pose wait
        // 0.5 ms too. Held through the sleep, pose 5 gives way to pose 6, which goes on arrival, and the lag is
        // gone.
        (
            1000.0,
            &[0.0, 1.0, 2.0, 4.5, 4.501, 5.0, 6.0, 7.0, 8.0],
            &[
                (0.0, 0),
                (1.0, 1),
                (2.0, 2),
                (4.5, 3),
                (4.501, 4),
                (6.0, 6),
                (7.0, 7),
                (8.0, 8),
            ],
        ),
        // A faster source (every 7 ms into 50 Hz): after the burst (0 and 7), each credit (at 20, 40, 60 ms)
        // finds a held pose up to 7 ms old and a fresher one due: the next arrival goes instead, SETTLE
        // (0.2 ms, under a quarter of the source interval) after it.
        (
            50.0,
            &[0.0, 7.0, 14.0, 21.0, 28.0, 35.0, 42.0, 49.0, 56.0, 63.0],
            &[(0.0, 0), (7.0, 1), (21.2, 3), (42.2, 6), (63.2, 9)],
        ),
    ];
    for (rate, arrivals, want) in cases {
        let arr: Vec<Duration> = arrivals.iter().map(|&a| ms(a)).collect();
        let got: Vec<(f64, usize)> = simulate(*rate, &arr)
            .sent
            .iter()
            .map(|&(t, i, _)| ((t.as_secs_f64() * 1e6).round() / 1e3, i))
            .collect();
        assert_eq!(&got, want, "{rate} Hz, arrivals {arrivals:?}");
    }
}

#[test]
fn superseded_poses_are_counted() {
    let run = simulate(100.0, &[0.0, 1.0, 2.0, 3.0, 4.0].map(ms));
    let sent: Vec<usize> = run.sent.iter().map(|s| s.1).collect();
    assert_eq!(sent, [0, 1, 4]);
    assert_eq!(run.sent.iter().map(|s| s.2).sum::<u64>(), 2);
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
fn the_rate_is_never_exceeded_and_a_sent_pose_barely_waits() {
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
        let sent = simulate(rate as f32, &arr).sent;
        let period = 1.0 / rate;
        let times: Vec<f64> = sent.iter().map(|s| s.0.as_secs_f64()).collect();
        // Any n sends span at least n - 2 periods (n = 3, 12: at most k + 2 sends in k = 1, 10 periods).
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
            sent.len() as f64 <= (times.last().unwrap() - times[0]) / period + 2.0,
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
        // The wait a sent pose adds: on average a small part of a source period (the sends go on arrivals, or a
        // settling time after them), never beyond a sink period plus the wait for a fresher pose.
        let waits: Vec<f64> = sent
            .iter()
            .map(|&(t, i, _)| (t - arr[i]).as_secs_f64())
            .collect();
        let mean = waits.iter().sum::<f64>() / waits.len() as f64;
        let max = waits.iter().copied().fold(0.0, f64::max);
        let settle = (0.25 / src).min(SETTLE.as_secs_f64());
        assert!(
            mean <= 0.1 / src + settle,
            "{src} → {rate} Hz: mean wait {:.3} ms",
            mean * 1e3
        );
        assert!(
            max <= period + 1.5 / src + 1e-6,
            "{src} → {rate} Hz: max wait {:.3} ms",
            max * 1e3
        );
    }
}

#[test]
fn at_the_source_rate_every_pose_goes_on_arrival() {
    // Jitter up to a third of a period either way: poses late or early by that much, none waits or is dropped.
    let arr = stream(1000.0, 0.33, 10.0);
    let sent = simulate(1000.0, &arr).sent;
    assert_eq!(sent.len(), arr.len());
    for &(t, i, superseded) in &sent {
        assert_eq!((t, superseded), (arr[i], 0), "pose {i}");
    }
}

#[test]
fn the_receiver_view_is_fresh_and_a_slow_sink_wakes_at_its_rate() {
    for &(src, rate) in &[(240.0, 60.0), (1000.0, 60.0), (1000.0, 120.0)] {
        let arr = stream(src, 0.2, 10.0);
        let run = simulate(rate as f32, &arr);
        // Each pose → the first send of it or a newer one: half a sink period on average, as good as the sink's
        // rate allows, plus at most a tenth of a source interval.
        let mut stale = Vec::new();
        let mut k = 0;
        for (i, a) in arr.iter().enumerate() {
            while k < run.sent.len() && run.sent[k].1 < i {
                k += 1;
            }
            if let Some(&(t, _, _)) = run.sent.get(k) {
                stale.push((t - *a).as_secs_f64());
            }
        }
        let mean = stale.iter().sum::<f64>() / stale.len() as f64;
        assert!(
            mean <= 0.5 / rate + 0.1 / src,
            "{src} → {rate} Hz: the receiver's view {:.3} ms old on average",
            mean * 1e3
        );
        // The sink wakes a few times per send (the credit, the fresher arrival), not on every pose.
        assert!(
            run.wakes <= 4 * run.sent.len() + 50,
            "{src} → {rate} Hz: {} wake-ups for {} sends",
            run.wakes,
            run.sent.len()
        );
    }
}

#[test]
fn the_newest_pose_is_the_one_sent() {
    let arr = stream(1000.0, 0.3, 2.0);
    for (t, i, _) in simulate(60.0, &arr).sent {
        // No pose newer than the one sent had arrived by the send.
        assert!(
            arr.get(i + 1).is_none_or(|&a| a > t),
            "pose {i} sent at {t:?}"
        );
    }
}

#[test]
fn at_the_source_rate_a_lag_after_a_late_pair_does_not_last() {
    // Every 200th pose is a period late and goes just before the next one (a stall of the capture), so both go
    // back to back on the burst credit.
    let mut arr = stream(1000.0, 0.1, 10.0);
    for k in (100..arr.len() - 1).step_by(200) {
        arr[k] = arr[k + 1] - Duration::from_micros(1);
    }
    let sent = simulate(1000.0, &arr).sent;
    let waited = sent
        .iter()
        .filter(|&&(t, i, _)| t - arr[i] > Duration::from_micros(1))
        .count();
    // The poses that wait are the few right after each late pair, not every pose after the first one.
    assert!(
        waited * 50 <= sent.len(),
        "{waited} of {} sent poses waited",
        sent.len()
    );
    assert!(sent.len() + 2 * arr.len() / 200 >= arr.len());
}
