//! What a suit's descriptor means for the skeleton: which channels drive which bone stages and limb lengths.
//!
//! Built from the CHANNEL messages alone (descriptors are authoritative: a suit with other stages, axes or fewer
//! channels works the same way). Used by the solver to compose rotations and by the synthesizer to drive a
//! virtual suit.

use crate::humanoid;
use crate::stages::MAX_STAGES;
use glam::Vec3;
use mocap_drivers::exo1::{ChannelDesc, ChannelKind, Descriptor, MAX_CHANNELS};
use serde_json::json;

/// The rotary stages of one bone.
#[derive(Debug, Clone, PartialEq)]
pub struct BoneStages {
    pub bone: usize,
    /// Channel index per stage, stage 0 first.
    pub channels: Vec<usize>,
    /// Unit axis per stage, in the bone's T-pose frame.
    pub axes: Vec<Vec3>,
    /// Encoder resolution per stage.
    pub bits: Vec<u8>,
}

/// A linear channel: the length of a bone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearChannel {
    pub channel: usize,
    pub bone: usize,
    pub bits: u8,
    pub range_min: f32,
    pub range_max: f32,
}

impl LinearChannel {
    pub fn length(&self, value: u16) -> f32 {
        let full = ((1u32 << self.bits.min(16)) - 1) as f32;
        self.range_min + value as f32 / full * (self.range_max - self.range_min)
    }
}

/// The meaning of a descriptor.
#[derive(Debug, Clone, PartialEq)]
pub struct SuitLayout {
    /// Bones with rotary stages, in skeleton (parent-first) order.
    pub bones: Vec<BoneStages>,
    pub linear: Vec<LinearChannel>,
    /// Stage count per humanoid bone (0 when unmeasured).
    pub stage_count: [usize; 55],
    /// Channels naming a bone the skeleton does not have, or otherwise unusable; kept for reporting.
    pub ignored: Vec<(usize, String)>,
    pub channels: usize,
}

impl SuitLayout {
    pub fn from_descriptor(d: &Descriptor) -> Self {
        let mut per_bone: Vec<Vec<(u8, usize, Vec3, u8)>> = vec![Vec::new(); 55];
        let mut linear = Vec::new();
        let mut ignored = Vec::new();
        for c in &d.channels {
            let i = c.index as usize;
            let Some(bone) = humanoid::bone_index(c.bone_str()) else {
                ignored.push((i, format!("unknown bone {:?}", c.bone_str())));
                continue;
            };
            match c.kind {
                ChannelKind::Rotary => {
                    let a = Vec3::new(c.axis[0] as f32, c.axis[1] as f32, c.axis[2] as f32);
                    if a.length() < 1e-6 || c.bits == 0 || c.bits > 16 {
                        ignored.push((
                            i,
                            "rotary channel with a zero axis or bad resolution".into(),
                        ));
                        continue;
                    }
                    per_bone[bone].push((c.stage, i, a.normalize(), c.bits));
                }
                ChannelKind::Linear => {
                    if c.bits == 0
                        || c.bits > 16
                        || c.range_max.partial_cmp(&c.range_min)
                            != Some(std::cmp::Ordering::Greater)
                    {
                        ignored.push((i, "linear channel with a bad range".into()));
                        continue;
                    }
                    linear.push(LinearChannel {
                        channel: i,
                        bone,
                        bits: c.bits,
                        range_min: c.range_min,
                        range_max: c.range_max,
                    });
                }
            }
        }
        let mut bones = Vec::new();
        let mut stage_count = [0usize; 55];
        for (bone, mut st) in per_bone.into_iter().enumerate() {
            if st.is_empty() {
                continue;
            }
            st.sort_by_key(|s| s.0);
            st.dedup_by_key(|s| s.0);
            if st.len() > MAX_STAGES {
                for s in &st[MAX_STAGES..] {
                    ignored.push((s.1, "more stages than supported".into()));
                }
                st.truncate(MAX_STAGES);
            }
            stage_count[bone] = st.len();
            bones.push(BoneStages {
                bone,
                channels: st.iter().map(|s| s.1).collect(),
                axes: st.iter().map(|s| s.2).collect(),
                bits: st.iter().map(|s| s.3).collect(),
            });
        }
        SuitLayout {
            bones,
            linear,
            stage_count,
            ignored,
            channels: d.channels.len(),
        }
    }
}

/// A channel's name: `<bone>_<stage>` for a rotary stage (`LeftUpperArm_0`), `<bone>_length` for a linear one.
pub fn encoder_channel_name(c: &ChannelDesc) -> String {
    match c.kind {
        ChannelKind::Rotary => format!("{}_{}", c.bone_str(), c.stage),
        ChannelKind::Linear => format!("{}_length", c.bone_str()),
    }
}

/// The channels of `d` that `layout` uses (a rotary stage or a linear length), as (channel index, name), in
/// descriptor order.
pub fn encoder_channels(d: &Descriptor, layout: &SuitLayout) -> Vec<(usize, String)> {
    let used = |i: usize| {
        i < MAX_CHANNELS
            && (layout.bones.iter().any(|b| b.channels.contains(&i))
                || layout.linear.iter().any(|l| l.channel == i))
    };
    d.channels
        .iter()
        .filter(|c| used(c.index as usize))
        .map(|c| (c.index as usize, encoder_channel_name(c)))
        .collect()
}

/// The descriptor as JSON, for recordings and tools.
pub fn descriptor_json(d: &Descriptor) -> serde_json::Value {
    json!({
        "ident": {
            "proto": d.ident.proto,
            "fw": format!("{}.{}", d.ident.fw_major, d.ident.fw_minor),
            "serial": d.ident.serial_str(),
            "channels": d.ident.channels,
            "max_rate_hz": d.ident.max_rate_hz,
            "rate_hz": d.ident.rate_hz,
        },
        "channels": d.channels.iter().map(|c| json!({
            "index": c.index,
            "kind": match c.kind { ChannelKind::Rotary => "rotary", ChannelKind::Linear => "linear" },
            "bits": c.bits,
            "bone": c.bone_str(),
            "stage": c.stage,
            "axis": c.axis,
            "range_min": c.range_min,
            "range_max": c.range_max,
        })).collect::<Vec<_>>(),
    })
}
