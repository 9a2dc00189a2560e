//! Self-calibration from a take's opening: the suit's T-pose hold gives the open, flat hand, the next steady pose
//! far from open is the fist, a steady pose after it with straight fingers and spread sensors far from open is
//! the spread hand ([`SelfCalibrator`], looking every [`ANALYSE_EVERY_S`] of stream time, not per sample).

use super::*;

/// Which sensors a pose check looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensors {
    Flexion,
    Spread,
}

/// Mean distance of `raw` from the open-hand values over the flexion (or spread) sensors, as a fraction of the
/// wire's range: how far a pose is from the open, flat hand.
pub fn deviation(
    model: GloveModel,
    full_scale: u16,
    open: &[f32],
    raw: &[u16],
    which: Sensors,
) -> f32 {
    let q = quantities(model);
    let sc = scale(model, full_scale);
    let span = (sc.max - sc.min).max(1) as f32;
    let (mut s, mut c) = (0.0f32, 0usize);
    for i in 0..q.len().min(open.len()).min(raw.len()) {
        let pick = match which {
            Sensors::Flexion => q[i].is_flexion(),
            Sensors::Spread => q[i].is_spread(),
        };
        if pick {
            s += (raw[i] as f32 - open[i]).abs();
            c += 1;
        }
    }
    if c == 0 {
        0.0
    } else {
        s / c as f32 / span
    }
}

/// A steady pose counts as a fist when its flexion sensors are this far from open (fraction of the range).
pub const FIST_DEVIATION: f32 = 0.06;
/// A steady pose counts as the spread hand when its spread sensors are this far from open, while its flexion
/// stays under [`SPREAD_MAX_FLEXION`] of the fist's.
pub const SPREAD_DEVIATION: f32 = 0.03;
pub const SPREAD_MAX_FLEXION: f32 = 0.3;
/// A pose is steady when no sensor moves more than this fraction of the range over [`STEADY_S`].
pub const STEADY_TOLERANCE: f32 = 0.03;

/// How a take's opening calibrates a glove: the first `hold_s` of samples are the open, flat hand (the suit's
/// T-pose hold); the next steady pose far from open is the fist; a steady pose after it with the fingers
/// straight and the spread sensors far from open is the spread hand.
pub struct SelfCalibrator {
    model: GloveModel,
    hand: Hand,
    full_scale: u16,
    hold_s: f64,
    t0: Option<f64>,
    samples: Vec<(f64, [u16; MAX_SENSORS])>,
    done: Option<GloveCalibration>,
    /// Stream time of the last analysis (the search runs every [`ANALYSE_EVERY_S`], not per sample).
    analysed_at: f64,
}

/// How often the calibrator looks for the opening poses, seconds of stream time.
pub const ANALYSE_EVERY_S: f64 = 0.1;

/// How long a pose must stay steady to count, seconds.
pub const STEADY_S: f64 = 0.5;
/// Give up looking for a fist this long after the hold, seconds.
pub const GIVE_UP_S: f64 = 12.0;

impl SelfCalibrator {
    pub fn new(model: GloveModel, hand: Hand, full_scale: u16, hold_s: f32) -> Self {
        let rate = model.nominal_rate_hz() as f64 * 1.5;
        let cap = ((hold_s as f64 + GIVE_UP_S + 1.0) * rate) as usize;
        SelfCalibrator {
            model,
            hand,
            full_scale,
            hold_s: hold_s as f64,
            t0: None,
            samples: Vec::with_capacity(cap),
            done: None,
            analysed_at: f64::NEG_INFINITY,
        }
    }

    /// The calibration once found.
    pub fn calibration(&self) -> Option<&GloveCalibration> {
        self.done.as_ref()
    }

    /// Feeds one sample (time in seconds on any clock). Returns the calibration the moment it is complete.
    pub fn push(&mut self, t: f64, raw: &[u16]) -> Option<&GloveCalibration> {
        if self.done.is_some() {
            return None;
        }
        let t0 = *self.t0.get_or_insert(t);
        if self.samples.len() < self.samples.capacity() {
            let mut v = [0u16; MAX_SENSORS];
            let n = raw.len().min(MAX_SENSORS);
            v[..n].copy_from_slice(&raw[..n]);
            self.samples.push((t - t0, v));
        }
        let elapsed = t - t0;
        if elapsed < self.hold_s + STEADY_S {
            return None;
        }
        let full = self.samples.len() == self.samples.capacity();
        let give_up = elapsed > self.hold_s + GIVE_UP_S || full;
        if elapsed - self.analysed_at < ANALYSE_EVERY_S && !give_up {
            return None;
        }
        self.analysed_at = elapsed;
        if let Some(c) = self.analyse(give_up) {
            self.done = Some(c);
        }
        self.done.as_ref()
    }

    fn mean(&self, range: std::ops::Range<usize>, n: usize) -> Vec<f32> {
        let mut m = vec![0.0f32; n];
        let k = range.len().max(1) as f32;
        for (_, v) in &self.samples[range] {
            for i in 0..n {
                m[i] += v[i] as f32 / k;
            }
        }
        m
    }

    /// Steady plateaus after the hold: index ranges where every sensor stays within a tolerance for `STEADY_S`.
    fn analyse(&self, give_up: bool) -> Option<GloveCalibration> {
        let q = quantities(self.model);
        let n = q.len();
        let sc = scale(self.model, self.full_scale);
        let span = (sc.max - sc.min) as f32;
        let hold_end = self
            .samples
            .partition_point(|(t, _)| *t < self.hold_s - 0.1);
        let hold_start = self
            .samples
            .partition_point(|(t, _)| *t < 0.2f64.min(self.hold_s * 0.2));
        if hold_end <= hold_start {
            return None;
        }
        let open = self.mean(hold_start..hold_end, n);
        let dev = |v: &[u16; MAX_SENSORS], which: Sensors| {
            deviation(self.model, self.full_scale, &open, &v[..n], which)
        };
        let (flexion, spreading) = (Sensors::Flexion, Sensors::Spread);
        let tol = STEADY_TOLERANCE * span;
        // Plateaus: maximal runs after the hold where a trailing STEADY_S window stays within `tol`.
        let mut plateaus: Vec<(usize, usize)> = Vec::new();
        let mut lo = hold_end;
        let mut run_start: Option<usize> = None;
        let mut mins = [0u16; MAX_SENSORS];
        let mut maxs = [0u16; MAX_SENSORS];
        for k in hold_end..self.samples.len() {
            let tk = self.samples[k].0;
            while self.samples[lo].0 < tk - STEADY_S {
                lo += 1;
            }
            let window_ok = tk - self.samples[lo].0 >= STEADY_S * 0.9 && {
                mins[..n].copy_from_slice(&self.samples[lo].1[..n]);
                maxs[..n].copy_from_slice(&self.samples[lo].1[..n]);
                for (_, v) in &self.samples[lo..=k] {
                    for i in 0..n {
                        mins[i] = mins[i].min(v[i]);
                        maxs[i] = maxs[i].max(v[i]);
                    }
                }
                (0..n).all(|i| (maxs[i] - mins[i]) as f32 <= tol)
            };
            match (window_ok, run_start) {
                (true, None) => run_start = Some(lo),
                (false, Some(s)) => {
                    plateaus.push((s, k));
                    run_start = None;
                }
                _ => {}
            }
        }
        let open_run = run_start;
        if let Some(s) = open_run {
            plateaus.push((s, self.samples.len()));
        }
        let mid = |(a, b): (usize, usize)| &self.samples[(a + b) / 2].1;
        // The fist: the first closed plateau whose flexion sensors are far from open.
        let fist_idx = plateaus
            .iter()
            .position(|&p| dev(mid(p), flexion) > FIST_DEVIATION);
        let Some(fi) = fist_idx else {
            return give_up.then(|| {
                let mut c = GloveCalibration::from_poses(
                    self.model,
                    self.hand,
                    self.full_scale,
                    &open,
                    None,
                    None,
                );
                c.warnings
                    .push("no steady fist after the T-pose hold".into());
                c
            });
        };
        let fist_p = plateaus[fi];
        let fist_still_running = fist_p.1 == self.samples.len();
        if fist_still_running && !give_up {
            return None;
        }
        let trim = |(a, b): (usize, usize)| {
            let edge = (b - a) / 6;
            (a + edge)..(b - edge).max(a + edge + 1)
        };
        let fist = self.mean(trim(fist_p), n);
        let fist_dev = dev(mid(fist_p), flexion);
        // The spread hand: the next plateau with straight fingers and spread sensors far from open.
        let has_spread_sensors = q.iter().any(Quantity::is_spread);
        let mut spread = None;
        if has_spread_sensors {
            for &p in &plateaus[fi + 1..] {
                let v = mid(p);
                if dev(v, flexion) < SPREAD_MAX_FLEXION * fist_dev
                    && dev(v, spreading) > SPREAD_DEVIATION
                {
                    if p.1 == self.samples.len() && !give_up {
                        return None;
                    }
                    spread = Some(self.mean(trim(p), n));
                    break;
                }
            }
            // Wait for a spread pose until the hand has been doing something else for a while.
            let t_after_fist =
                self.samples.last().map(|s| s.0).unwrap_or(0.0) - self.samples[fist_p.1 - 1].0;
            if spread.is_none() && t_after_fist < 2.0 * STEADY_S + 1.0 && !give_up {
                return None;
            }
        }
        let mut c = GloveCalibration::from_poses(
            self.model,
            self.hand,
            self.full_scale,
            &open,
            Some(&fist),
            spread.as_deref(),
        );
        if has_spread_sensors && spread.is_none() {
            c.warnings
                .push("no spread pose: spread gains are nominal".into());
        }
        Some(c)
    }
}
