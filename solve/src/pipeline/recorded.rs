//! What the pipeline replays: a take's devices, each its recorded reads and descriptors.
//!
//! The daemon's take reader (`mocapd::recording::Take`) reads the file and implements [`RecordedTake`]; the solve
//! side sees only the bytes as read and their receive times.

/// One device's channels in a take.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DeviceTake {
    /// Device name, from the topic `/device/<name>/...`.
    pub name: String,
    /// Driver, from the channel metadata.
    pub driver: String,
    /// Port path, from the channel metadata.
    pub port: String,
    /// Every read, in file order: host receive time (ns) and the bytes exactly as read.
    pub raw: Vec<(u64, Vec<u8>)>,
    /// Descriptors, in file order.
    pub descriptors: Vec<serde_json::Value>,
}

impl DeviceTake {
    /// The recorded reads as the replay transport takes them.
    pub fn replay_chunks(&self) -> Vec<mocap_drivers::ReplayChunk> {
        self.raw
            .iter()
            .map(|(t, b)| mocap_drivers::ReplayChunk {
                rx_time_ns: *t,
                data: b.clone(),
            })
            .collect()
    }
}

/// A recorded take as the pipeline replays it: its devices, in the order their channels appear.
pub trait RecordedTake {
    fn devices(&self) -> &[DeviceTake];
}

impl RecordedTake for [DeviceTake] {
    fn devices(&self) -> &[DeviceTake] {
        self
    }
}
