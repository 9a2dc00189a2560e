//! The EXO-1 exoskeleton suit: wire codec, streaming decoder, host driver and suit emulator (protocol in `docs/exo1.md`).

pub mod codec;
pub mod decoder;
pub mod driver;
pub mod emulator;
pub mod messages;

pub use codec::{
    crc16, decode_frame, decode_frame_in_place, encode, parse_message, DecodeError, EncodeError,
    MAX_ENCODED, MAX_FRAME,
};
pub use decoder::{DecodeStats, StreamDecoder};
pub use driver::{DriverConfig, DriverError, DriverEvent, DriverStats, ExoDriver};
pub use emulator::{
    default_layout, EmulatorConfig, EmulatorStats, SampleSource, SuitEmulator, VecSource,
};
pub use messages::*;
