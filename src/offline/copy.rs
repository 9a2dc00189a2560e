//! `replay --out`: a copy of the take with the re-solved poses, calibration and skeleton, streamed
//! ([`copy_streamed`]): the devices' reads copied as the take is read again, one pass per device, then the
//! truth, then the poses set aside by the re-solve (with the gloves' hands joined), the messages in the
//! order the whole-take copy wrote them.

use super::commands::EachPose;
use super::replay::{SuitSummary, TakeHead};
use crate::recording::{self, TakeMessage, TakeVisitor, TakeWriter, Topic};
use std::path::Path;

/// Writes a copy of the take at `path` (`head`) with its re-solve: `summary`, and `poses`, which hands the
/// poses in order to the function it is given.
pub(super) fn copy_streamed(
    path: &Path,
    head: &TakeHead,
    summary: &SuitSummary,
    poses: &mut dyn FnMut(&mut EachPose<'_>) -> anyhow::Result<()>,
    out: &Path,
) -> anyhow::Result<()> {
    let mut w = TakeWriter::create_output(out)?;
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
    poses(&mut |p| {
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
