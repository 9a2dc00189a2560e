//! `mocapd calibrate`: walks an operator through the glove calibration poses live (open flat hand, fist, spread) and stores the result.
//!
//! Each step prints what to do, then waits until every glove has held a steady pose that fits the step for
//! [`HOLD`]: steady means no sensor moves more than [`STEADY_TOLERANCE`] of its range, and "fits" is the same
//! test a take's self-calibration uses (a fist is far from open on the flexion sensors; the spread hand is far
//! on the spread sensors with the fingers straight). The mean of the held window is the pose. The output is
//! `{"gloves": [...]}`, which `--calibration` of `run` and `replay` reads.

use super::gloves::{GloveMsg, GloveSpec, GloveThreads, Opener};
use anyhow::{bail, Context};
use mocap_drivers::glove::MAX_SENSORS;
use mocap_drivers::Hand;
use mocap_solve::gloves::{
    deviation, GloveCalibration, Sensors, FIST_DEVIATION, SPREAD_DEVIATION, SPREAD_MAX_FLEXION,
    STEADY_TOLERANCE,
};
use std::collections::VecDeque;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// How long a pose must be held.
pub const HOLD: Duration = Duration::from_secs(1);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    Open,
    Fist,
    Spread,
}

impl Step {
    fn prompt(self) -> &'static str {
        match self {
            Step::Open => "Hold both hands open and flat, fingers together (arms out in the T-pose), and keep still.",
            Step::Fist => "Now make tight fists and hold them.",
            Step::Spread => "Now open the hands flat and spread the fingers and thumbs as wide as they go.",
        }
    }
}

struct Glove {
    spec: GloveSpec,
    hand: Hand,
    window: VecDeque<(Instant, [u16; MAX_SENSORS])>,
    open: Option<Vec<f32>>,
    fist: Option<Vec<f32>>,
    spread: Option<Vec<f32>>,
    /// Held the current step.
    held: Option<Vec<f32>>,
}

impl Glove {
    fn n(&self) -> usize {
        self.spec.model.sensors()
    }

    /// The held pose, if the window is long, steady, and fits `step`.
    fn check(&self, step: Step, now: Instant) -> Option<Vec<f32>> {
        let first = self.window.front()?.0;
        if now.duration_since(first) < HOLD.mul_f32(0.9) || self.window.len() < 5 {
            return None;
        }
        let n = self.n();
        let sc = mocap_solve::gloves::scale(self.spec.model, self.spec.full_scale);
        let tol = STEADY_TOLERANCE * (sc.max - sc.min) as f32;
        let mut mean = vec![0.0f32; n];
        for i in 0..n {
            let (lo, hi) = self.window.iter().fold((u16::MAX, 0), |(lo, hi), (_, v)| {
                (lo.min(v[i]), hi.max(v[i]))
            });
            if (hi - lo) as f32 > tol {
                return None;
            }
            mean[i] = self.window.iter().map(|(_, v)| v[i] as f32).sum::<f32>()
                / self.window.len() as f32;
        }
        let as_u16: Vec<u16> = mean.iter().map(|v| v.round() as u16).collect();
        let (m, fs) = (self.spec.model, self.spec.full_scale);
        let fits = match step {
            Step::Open => true,
            Step::Fist => {
                deviation(m, fs, self.open.as_deref()?, &as_u16, Sensors::Flexion) > FIST_DEVIATION
            }
            Step::Spread
                if !mocap_solve::gloves::quantities(m)
                    .iter()
                    .any(|q| q.is_spread()) =>
            {
                true
            }
            Step::Spread => {
                let open = self.open.as_deref()?;
                let fist = self.fist.as_deref()?;
                let fist_u16: Vec<u16> = fist.iter().map(|v| v.round() as u16).collect();
                let fist_dev = deviation(m, fs, open, &fist_u16, Sensors::Flexion);
                deviation(m, fs, open, &as_u16, Sensors::Flexion) < SPREAD_MAX_FLEXION * fist_dev
                    && deviation(m, fs, open, &as_u16, Sensors::Spread) > SPREAD_DEVIATION
            }
        };
        fits.then_some(mean)
    }
}

/// Runs the guided calibration on the given gloves (one opener each) and returns one calibration per glove.
pub fn calibrate(
    specs: &[GloveSpec],
    hands: &[Hand],
    openers: Vec<Opener>,
    step_timeout: Duration,
    stop: &'static AtomicBool,
    say: &mut dyn FnMut(&str),
) -> anyhow::Result<Vec<GloveCalibration>> {
    if specs.is_empty() {
        bail!("no glove to calibrate (give --glove MODEL:PATH)");
    }
    let mut gloves: Vec<Glove> = specs
        .iter()
        .zip(hands)
        .map(|(s, h)| Glove {
            spec: s.clone(),
            hand: *h,
            window: VecDeque::with_capacity(512),
            open: None,
            fist: None,
            spread: None,
            held: None,
        })
        .collect();
    let threads = GloveThreads::spawn(
        specs
            .iter()
            .cloned()
            .zip(hands.iter().copied())
            .zip(openers)
            .map(|((s, h), o)| (s, h, o))
            .collect(),
        stop,
        true,
    )?;
    let any_spread = specs.iter().any(|s| {
        mocap_solve::gloves::quantities(s.model)
            .iter()
            .any(|q| q.is_spread())
    });
    let mut steps = vec![Step::Open, Step::Fist];
    if any_spread {
        steps.push(Step::Spread);
    }
    let result = (|| -> anyhow::Result<()> {
        for step in steps {
            say(step.prompt());
            for g in &mut gloves {
                g.window.clear();
                g.held = None;
            }
            let deadline = Instant::now() + step_timeout;
            let mut last_note = Instant::now();
            loop {
                if stop.load(std::sync::atomic::Ordering::Relaxed) {
                    bail!("interrupted");
                }
                let now = Instant::now();
                if now >= deadline {
                    let waiting: Vec<String> = gloves
                        .iter()
                        .filter(|g| g.held.is_none())
                        .map(|g| format!("glove-{}", g.hand))
                        .collect();
                    bail!(
                        "{} did not hold the pose steadily for {} s within {} s",
                        waiting.join(" and "),
                        HOLD.as_secs_f32(),
                        step_timeout.as_secs()
                    );
                }
                match threads.rx.recv_timeout(Duration::from_millis(50)) {
                    Ok(GloveMsg::Sample { glove, sample, .. }) => {
                        let Some(g) = gloves.get_mut(glove as usize) else {
                            continue;
                        };
                        if g.held.is_some() || sample.model != g.spec.model {
                            continue;
                        }
                        let mut v = [0u16; MAX_SENSORS];
                        v[..sample.n as usize].copy_from_slice(sample.values());
                        g.window.push_back((now, v));
                        while g
                            .window
                            .front()
                            .is_some_and(|(t, _)| now.duration_since(*t) > HOLD)
                        {
                            g.window.pop_front();
                        }
                        if let Some(mean) = g.check(step, now) {
                            say(&format!("  glove-{}: got it", g.hand));
                            g.held = Some(mean);
                        }
                    }
                    Ok(GloveMsg::Disconnected { glove, why, .. }) => {
                        say(&format!(
                            "  glove-{}: {why}",
                            gloves.get(glove as usize).map_or(Hand::Left, |g| g.hand)
                        ));
                    }
                    Ok(_) => {}
                    Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
                    Err(crossbeam_channel::RecvTimeoutError::Disconnected) => {
                        bail!("the glove threads stopped")
                    }
                }
                if now.duration_since(last_note) > Duration::from_secs(5) {
                    last_note = now;
                    say("  ... waiting for a steady pose");
                }
                if gloves.iter().all(|g| g.held.is_some()) {
                    break;
                }
            }
            for g in &mut gloves {
                let m = g.held.take();
                match step {
                    Step::Open => g.open = m,
                    Step::Fist => g.fist = m,
                    Step::Spread => g.spread = m,
                }
            }
        }
        Ok(())
    })();
    threads.stop();
    result?;
    let mut out = Vec::new();
    for g in &gloves {
        let open = g.open.as_deref().context("no open hand")?;
        let mut c = GloveCalibration::from_poses(
            g.spec.model,
            g.hand,
            g.spec.full_scale,
            open,
            g.fist.as_deref(),
            g.spread.as_deref(),
        );
        c.source = "guided".into();
        out.push(c);
    }
    Ok(out)
}
