//! `replay --out`: a copy of the take with the re-solved poses, calibration and skeleton, from the take in
//! memory ([`copy_with_poses`], takes with gloves) or streamed ([`copy_streamed`]: the devices' reads copied
//! as the take is read again, one pass per device, then the truth, then the poses set aside by the re-solve),
//! the same messages in the same order either way.

use super::replay::{SuitSummary, TakeHead};
use super::spill::Spill;
use crate::recording::{self, Take, TakeMessage, TakeVisitor, TakeWriter, Topic};
use mocap_solve::pipeline;
use std::path::Path;

/// Writes a copy of a take with re-solved poses, calibration and skeleton.
pub(super) fn copy_with_poses(
    take: &Take,
    r: &pipeline::Replayed,
    out: &Path,
) -> anyhow::Result<()> {
    let mut w = TakeWriter::create(out)?;
    if let Some(m) = &take.meta {
        w.write_json(recording::TOPIC_META, 0, m)?;
    }
    for dev in &take.devices {
        let ch = w.add_device(&dev.name, &dev.driver, &dev.port)?;
        for d in &dev.descriptors {
            w.write_descriptor(&ch, 0, d)?;
        }
        for (t, b) in &dev.raw {
            w.write_raw(&ch, *t, b)?;
        }
    }
    if let Some(c) = &r.calibration {
        w.write_json(recording::TOPIC_CALIBRATION, 0, &c.to_json())?;
    }
    if let Some(s) = &r.skeleton {
        w.write_json(recording::TOPIC_SKELETON, 0, &crate::skeleton_json(s))?;
    }
    for t in &take.truth {
        w.write_pose(
            recording::TOPIC_POSE_TRUTH,
            0,
            t.seq,
            t.t_us,
            t.flags,
            t.root,
            &t.rotations,
        )?;
    }
    for (p, &host_ns) in r.poses.iter().zip(&r.host_ns) {
        w.write_pose(
            recording::TOPIC_POSE_SOLVED,
            host_ns,
            p.seq,
            p.t_us,
            p.flags,
            p.root,
            &p.local,
        )?;
    }
    w.finish()?;
    Ok(())
}

/// As [`copy_with_poses`], streamed: `head` is the take at `path`, `summary` and `spill` its re-solve.
pub(super) fn copy_streamed(
    path: &Path,
    head: &TakeHead,
    summary: &SuitSummary,
    spill: &mut Spill,
    out: &Path,
) -> anyhow::Result<()> {
    let mut w = TakeWriter::create(out)?;
    if let Some(m) = &head.take.meta {
        w.write_json(recording::TOPIC_META, 0, m)?;
    }
    for (i, dev) in head.take.devices.iter().enumerate() {
        let ch = w.add_device(&dev.name, &dev.driver, &dev.port)?;
        for d in &dev.descriptors {
            w.write_descriptor(&ch, 0, d)?;
        }
        struct Reads<'a> {
            device: usize,
            w: &'a mut TakeWriter,
            ch: &'a recording::DeviceChannels,
        }
        impl TakeVisitor for Reads<'_> {
            fn wants(&self, topic: Topic) -> bool {
                topic == Topic::Raw
            }
            fn message(&mut self, m: TakeMessage<'_>) -> anyhow::Result<()> {
                match m {
                    TakeMessage::Raw {
                        device,
                        log_ns,
                        data,
                    } if device == self.device => Ok(self.w.write_raw(self.ch, log_ns, data)?),
                    _ => Ok(()),
                }
            }
        }
        recording::visit_take(
            path,
            &mut Reads {
                device: i,
                w: &mut w,
                ch: &ch,
            },
        )?;
    }
    if let Some(c) = &summary.calibration {
        w.write_json(recording::TOPIC_CALIBRATION, 0, &c.to_json())?;
    }
    if let Some(s) = &summary.skeleton {
        w.write_json(recording::TOPIC_SKELETON, 0, &crate::skeleton_json(s))?;
    }
    struct Truth<'a>(&'a mut TakeWriter);
    impl TakeVisitor for Truth<'_> {
        fn wants(&self, topic: Topic) -> bool {
            topic == Topic::Truth
        }
        fn message(&mut self, m: TakeMessage<'_>) -> anyhow::Result<()> {
            if let TakeMessage::Truth(t) = m {
                self.0.write_pose(
                    recording::TOPIC_POSE_TRUTH,
                    0,
                    t.seq,
                    t.t_us,
                    t.flags,
                    t.root,
                    &t.rotations,
                )?;
            }
            Ok(())
        }
    }
    recording::visit_take(path, &mut Truth(&mut w))?;
    spill.read(&mut |p| {
        w.write_pose(
            recording::TOPIC_POSE_SOLVED,
            p.host_ns.unwrap_or(0),
            p.seq,
            p.t_us,
            p.flags,
            p.root,
            &p.local,
        )?;
        Ok(())
    })?;
    w.finish()?;
    Ok(())
}
