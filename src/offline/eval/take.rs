//! `mocapd eval TAKE` streamed: the solved poses (recorded, or re-solved) set aside on disk, then the truth
//! read in order and joined to them by sequence number as both advance, each error set aside
//! ([`SortedSpill`]) until its statistics are taken, so memory does not grow with the take and the report is
//! the whole-take one to the bit.

use super::super::commands::{recorded_poses, solve_streamed, PoseCursor, Poses};
use super::super::replay::{StoredCalibration, TakeHead};
use super::super::sorted_spill::SortedSpill;
use super::super::spill::Spill;
use super::hand_truth::{HandTruth, MAX_SEQ};
use super::hands::{clip_truth, HandEval};
use super::{ErrorSeries, Evaluator, Stats};
use crate::recording::{PoseRecord, TakeMessage, TakeVisitor, Topic};
use anyhow::{bail, Context};
use mocap_solve::solver::BONES;
use std::path::Path;

impl ErrorSeries for SortedSpill {
    fn push(&mut self, series: usize, v: f32) -> anyhow::Result<()> {
        SortedSpill::push(self, series, v)
    }
    fn stats(&mut self, series: usize) -> anyhow::Result<Stats> {
        SortedSpill::stats(self, series)
    }
}

/// The report of `eval TAKE`, streamed (the gloves' hands measured as they are solved, against their truth
/// set aside by sample: [`super::hand_truth`]); `None` when the take cannot be streamed (its truth or solved
/// sequence numbers do not increase, so joining them as they come would not be the whole-take join, or a
/// glove's are out of range): the caller then reads it whole.
pub fn eval_streamed(path: &Path) -> anyhow::Result<Option<super::EvalReport>> {
    let head = TakeHead::read(path)?;
    if head.truth == 0 {
        bail!(
            "{}: the take has no ground truth (/pose/truth); only synthesized takes do",
            path.display()
        );
    }
    head.warn(path);
    let devices = mocap_solve::pipeline::glove_devices(&head.take);
    let Some(mut truths) = hand_truths(path, &devices)? else {
        return Ok(None);
    };
    let recorded = head.solved > 0;
    if recorded {
        if let Some(v) = &head.take.skeleton {
            serde_json::from_value::<mocap_solve::skeleton::Skeleton>(v.clone())
                .with_context(|| format!("{}: bad /skeleton", path.display()))?;
        }
    } else {
        eprintln!(
            "{}: no recorded poses; re-solving from the raw bytes",
            path.display()
        );
    }
    let mut hands = Vec::with_capacity(devices.len());
    for d in &devices {
        let n = HandEval::<SortedSpill>::series(d.model);
        hands.push(HandEval::new(d.model, SortedSpill::new(n)?));
    }
    let r = solve_streamed(
        path,
        &head,
        StoredCalibration::default(),
        !recorded,
        &mut |i, h| match truths[i].get(h.seq)? {
            Some(t) => hands[i].push(&h.angles, &t),
            None => Ok(()),
        },
    )?;
    drop(truths);
    let summary = r.summary;
    let mut poses = match r.kept {
        Some((_, p)) => p,
        None => {
            let mut s = Spill::new()?;
            recorded_poses(path, &mut |p| s.push(&p))?;
            Poses::recorded(s)
        }
    };
    let desc = summary.descriptor.context("no descriptor in the take")?;
    let layout = mocap_solve::layout::SuitLayout::from_descriptor(&desc);
    let from = head
        .take
        .meta
        .as_ref()
        .and_then(|m| m.get("clip_start_seq"))
        .and_then(|v| v.as_u64())
        .unwrap_or(0);
    let mut join = Join {
        eval: Evaluator::new(&layout, from, SortedSpill::new(2 * BONES)?),
        solved: poses.cursor()?,
        cur: None,
        started: false,
        last_truth: None,
        ordered: true,
    };
    crate::recording::visit_take(path, &mut join)?;
    if !join.ordered {
        return Ok(None);
    }
    let mut report = join.eval.finish()?;
    for (h, (device, calibration)) in hands.into_iter().zip(&r.gloves) {
        report.hands.push(h.finish(device, calibration.as_ref())?);
    }
    Ok(Some(report))
}

/// Each glove's `/hand/truth` set aside by sample (see [`super::hand_truth`]); `None` if a sequence number
/// is out of its range.
fn hand_truths(
    path: &Path,
    devices: &[mocap_solve::pipeline::GloveDevice],
) -> anyhow::Result<Option<Vec<HandTruth>>> {
    struct Pass<'a> {
        devices: &'a [mocap_solve::pipeline::GloveDevice],
        truths: Vec<HandTruth>,
        in_range: bool,
    }
    impl TakeVisitor for Pass<'_> {
        fn wants(&self, topic: Topic) -> bool {
            topic == Topic::HandTruth
        }
        fn message(&mut self, m: TakeMessage<'_>) -> anyhow::Result<()> {
            if let TakeMessage::HandTruth(v) = m {
                for (d, t) in self.devices.iter().zip(&mut self.truths) {
                    if let Some((seq, a)) = clip_truth(&v, &d.device) {
                        if seq > MAX_SEQ {
                            self.in_range = false;
                        } else {
                            t.put(seq, &a)?;
                        }
                    }
                }
            }
            Ok(())
        }
    }
    let mut pass = Pass {
        devices,
        truths: devices
            .iter()
            .map(|_| HandTruth::new())
            .collect::<anyhow::Result<_>>()?,
        in_range: true,
    };
    if !devices.is_empty() {
        crate::recording::visit_take(path, &mut pass)?;
    }
    Ok(pass.in_range.then_some(pass.truths))
}

/// The truth joined to the solved poses by sequence number, both in increasing order.
struct Join<'a> {
    eval: Evaluator<'a, SortedSpill>,
    solved: PoseCursor<'a>,
    /// The solved pose at the cursor.
    cur: Option<super::super::export::TimedPose>,
    started: bool,
    last_truth: Option<u64>,
    /// Both sequences increased so far.
    ordered: bool,
}

impl Join<'_> {
    /// The solved pose of sequence number `seq`, if any (the cursor moves up to it).
    fn seek(&mut self, seq: u64) -> anyhow::Result<()> {
        if !self.started {
            self.cur = self.solved.next()?;
            self.started = true;
        }
        while let Some(c) = self.cur {
            if c.seq >= seq {
                break;
            }
            self.cur = self.solved.next()?;
            if self.cur.is_some_and(|n| n.seq <= c.seq) {
                self.ordered = false;
            }
        }
        Ok(())
    }

    fn truth(&mut self, t: &PoseRecord) -> anyhow::Result<()> {
        if self.last_truth.is_some_and(|l| t.seq <= l) {
            self.ordered = false;
        }
        self.last_truth = Some(t.seq);
        self.seek(t.seq)?;
        let s = self.cur.filter(|c| c.seq == t.seq);
        self.eval.push(t, s.as_ref().map(|c| (c.root, &c.local)))
    }
}

impl TakeVisitor for Join<'_> {
    fn wants(&self, topic: Topic) -> bool {
        topic == Topic::Truth
    }
    fn message(&mut self, m: TakeMessage<'_>) -> anyhow::Result<()> {
        match m {
            TakeMessage::Truth(t) if self.ordered => self.truth(&t),
            _ => Ok(()),
        }
    }
}
