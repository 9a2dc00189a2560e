//! Device drivers for mocapd: the EXO-1 suit protocol, its host driver and suit emulator, and the transports they run over.
//!
//! Principal types: [`Transport`] (with [`SerialTransport`] and [`ReplayTransport`]),
//! [`exo1::StreamDecoder`] (pure, allocation-free frame decoder), [`exo1::ExoDriver`] (host-side
//! handshake state machine) and [`exo1::SuitEmulator`] (device side, for tests and demos).
//!
//! ```
//! use mocap_drivers::{exo1::{ExoDriver, DriverConfig, DriverEvent, encode, Message}, ReplayTransport};
//! use std::time::Duration;
//!
//! let mut frame = [0u8; 16];
//! let n = encode(&Message::Ping { token: 0xDEAD_BEEF }, &mut frame).unwrap();
//! assert_eq!(&frame[..n], &[0x08, 0x04, 0xef, 0xbe, 0xad, 0xde, 0x61, 0x6c, 0x00]);
//!
//! let mut driver = ExoDriver::new(ReplayTransport::from_bytes(&frame[..n], 4), DriverConfig::default());
//! let mut raw = 0;
//! while driver.poll(Duration::from_millis(10), &mut |ev| if let DriverEvent::Raw { bytes, .. } = ev { raw += bytes.len() }).is_ok() {}
//! assert_eq!(raw, n);
//! ```
//!
//! Permissions: on Linux the suit is a CDC-ACM port (`/dev/ttyACM*`), readable by the `dialout`
//! (or `uucp`) group.
#![deny(missing_docs)]

pub mod cyberglove;
pub mod exo1;
pub mod fivedt;
pub mod glove;
pub mod hid;
pub mod opengloves;
pub mod sched;
pub mod transport;

pub use exo1::{
    decode_frame, default_layout, encode, Descriptor, DriverConfig, DriverError, DriverEvent,
    DriverStats, ExoDriver, Message, Sample, StreamDecoder, SuitEmulator,
};
pub use fivedt::{FiveDtDriver, FiveDtStats};
pub use glove::{GloveDriver, GloveError, GloveEvent, GloveInfo, GloveModel, GloveSample, Hand};
pub use hid::{HidDeviceInfo, HidTransport};
pub use transport::{
    wall_ns, ReplayChunk, ReplayTransport, SerialTransport, Transport, TransportError,
};
