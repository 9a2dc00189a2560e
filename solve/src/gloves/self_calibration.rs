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
    /// The plateau scan so far: each analysis goes on from where the last one stopped, so its cost is the new
    /// samples', not the whole opening's (it runs on the capture thread; a rescan of 12 s took up to a
    /// millisecond there, 20 times a second with two gloves).
    scan: Scan,
}

/// Where the plateau scan of [`SelfCalibrator::analyse`] stopped: the scan of sample k depends only on the samples
/// up to k and on where the hold ends, so resuming it gives what a scan from the start would.
#[derive(Debug, Clone, Default)]
struct Scan {
    /// The hold's end the scan started from (a different one starts it again).
    hold_end: usize,
    /// The next sample to scan.
    next: usize,
    /// Start of the trailing `STEADY_S` window at `next - 1`.
    lo: usize,
    /// The plateau still running at `next - 1`, if any.
    run_start: Option<usize>,
    /// Closed plateaus, as index ranges.
    plateaus: Vec<(usize, usize)>,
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
            scan: Scan::default(),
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
    fn analyse(&mut self, give_up: bool) -> Option<GloveCalibration> {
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
        // Plateaus: maximal runs after the hold where a trailing STEADY_S window stays within `tol`, scanned on
        // from where the last analysis stopped.
        if self.scan.hold_end != hold_end || self.scan.next < hold_end {
            self.scan = Scan {
                hold_end,
                next: hold_end,
                lo: hold_end,
                run_start: None,
                plateaus: Vec::new(),
            };
        }
        let scan = &mut self.scan;
        let samples = &self.samples;
        let mut mins = [0u16; MAX_SENSORS];
        let mut maxs = [0u16; MAX_SENSORS];
        for k in scan.next..samples.len() {
            let tk = samples[k].0;
            while samples[scan.lo].0 < tk - STEADY_S {
                scan.lo += 1;
            }
            let lo = scan.lo;
            let window_ok = tk - samples[lo].0 >= STEADY_S * 0.9 && {
                mins[..n].copy_from_slice(&samples[lo].1[..n]);
                maxs[..n].copy_from_slice(&samples[lo].1[..n]);
                for (_, v) in &samples[lo..=k] {
                    for i in 0..n {
                        mins[i] = mins[i].min(v[i]);
                        maxs[i] = maxs[i].max(v[i]);
                    }
                }
                (0..n).all(|i| (maxs[i] - mins[i]) as f32 <= tol)
            };
            match (window_ok, scan.run_start) {
                (true, None) => scan.run_start = Some(lo),
                (false, Some(s)) => {
                    scan.plateaus.push((s, k));
                    scan.run_start = None;
                }
                _ => {}
            }
        }
        scan.next = samples.len();
        let mut plateaus = scan.plateaus.clone();
        if let Some(s) = scan.run_start {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// A CyberGlove's opening as raw words at 150 Hz, with noise: the open hand for the 1.5 s hold, then, `fist`:
    /// a fist, the open hand again and the spread hand, each steady for a while; then `then` seconds of a slow
    /// sine (never steady).
    fn opening(fist: bool, then: f64) -> Vec<(f64, Vec<u16>)> {
        let model = GloveModel::CyberGlove22;
        let q = quantities(model);
        let sc = scale(model, 255);
        let span = f64::from(sc.max - sc.min);
        let mut rng = Rng::new(7);
        let word = |flex: f64, spread: f64, i: usize, rng: &mut Rng| {
            let x = if q[i].is_spread() { spread } else { flex };
            (f64::from(sc.min) + span * (0.3 + x) + rng.gauss() * 0.3).round() as u16
        };
        let mut phases = vec![(0.0, 0.0, 2.0)];
        if fist {
            phases.extend([(0.35, 0.0, 1.2), (0.0, 0.0, 1.0), (0.0, 0.2, 1.2)]);
        }
        let (mut out, mut t) = (Vec::new(), 0.0);
        for (flex, spread, secs) in phases {
            let until = t + secs;
            while t < until {
                out.push((
                    t,
                    (0..q.len())
                        .map(|i| word(flex, spread, i, &mut rng))
                        .collect(),
                ));
                t += 1.0 / 150.0;
            }
        }
        let until = t + then;
        while t < until {
            let x = 0.2 + 0.15 * (t * 8.0).sin();
            out.push((
                t,
                (0..q.len())
                    .map(|i| word(x, x * 0.5, i, &mut rng))
                    .collect(),
            ));
            t += 1.0 / 150.0;
        }
        out
    }

    /// The scan resumed at each analysis gives what a scan from the start gives, analysis for analysis.
    #[test]
    fn the_resumed_scan_finds_what_a_whole_rescan_finds() {
        for (with_fist, then) in [(true, 1.5), (false, 14.0)] {
            let stream = opening(with_fist, then);
            let model = GloveModel::CyberGlove22;
            let mut resumed = SelfCalibrator::new(model, Hand::Right, 255, 1.5);
            let mut rescanned = SelfCalibrator::new(model, Hand::Right, 255, 1.5);
            let mut found = None;
            for (t, v) in &stream {
                rescanned.scan = Scan::default();
                let a = resumed.push(*t, v).cloned();
                let b = rescanned.push(*t, v).cloned();
                assert_eq!(a, b, "at t = {t}");
                found = found.or(a);
            }
            let c = found.expect("calibrated from the opening");
            assert_eq!(
                c.warnings.iter().any(|w| w.contains("no steady fist")),
                !with_fist,
                "{:?}",
                c.warnings
            );
        }
    }
}
