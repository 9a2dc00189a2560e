//! CyberGlove II/III over serial (115200 8N1): protocol codec, streaming decoder, host driver and device-side emulator (`docs/cyberglove.md`).
//!
//! Principal types: [`RecordFormat`] (how records are framed), [`CyberDecoder`] (pure,
//! allocation-free, resynchronising), [`CyberGloveDriver`] (handshake, fallback, live drain or
//! replay; implements [`crate::GloveDriver`]) and [`GloveEmulator`] (the glove's end, for tests
//! and the synth).
//!
//! ```
//! use mocap_drivers::cyberglove::{encode_record, CyberDecoder, CyberItem, RecordFormat};
//! use mocap_drivers::GloveModel;
//!
//! let f = RecordFormat::cyberglove(GloveModel::CyberGlove18);
//! let values: Vec<u16> = (1..=18).map(|i| i * 10).collect();
//! let mut rec = [0u8; 32];
//! let n = encode_record(&f, b'S', &values, 0, None, &mut rec);
//! assert_eq!(n, 20);
//! assert_eq!((rec[0], rec[19]), (b'S', 0));
//!
//! let mut d = CyberDecoder::new(f);
//! let mut got = Vec::new();
//! for b in &rec[..n] {
//!     d.push(std::slice::from_ref(b), &mut |item| {
//!         if let CyberItem::Record { values, .. } = item {
//!             got.extend_from_slice(values);
//!         }
//!     });
//! }
//! assert_eq!(got, values);
//! ```

pub mod codec;
pub mod decoder;
pub mod driver;
pub mod emulator;

pub use codec::{
    detect_format, encode_echo, encode_internal_reply, encode_poll_error, encode_query_reply,
    encode_record, model_for_sensors, query_value_len, GloveErrorCode, RecordFormat, TimeIndex,
    BAUD, MAX_ERROR_CODES, MAX_EXTRA, MAX_RECORD, MAX_TIME_FIELD, STATUS_LIGHT, STATUS_PLUGGED,
    STATUS_SWITCH, TIME_FIELD_LEN,
};
pub use decoder::{CyberDecoder, CyberItem, CyberStats};
pub use driver::{CyberGloveDriver, HANDSHAKE_TIMEOUT, POLL_RETRY, READ_BUF, STALL_RESTART, STOP};
pub use emulator::{EmulatorConfig, EmulatorStats, GloveEmulator, EMULATOR_STATUS};
