//! LucidGloves / OpenGloves gloves (alpha encoding over serial, 115200 8N1): line codec in both directions, streaming line decoder, host driver and glove emulator.
//!
//! The glove sends one ASCII line per sample, `A<curl>B…E…F<joyX>G<joyY>P<trigger>` plus
//! presence-only button letters and optional `(AB)`..`(EB)` splay fields; the host answers every
//! line with its queued force feedback (`A..E`, 0..1000) plus `\n`. Grammar and sources:
//! `docs/opengloves.md`.
//!
//! ```
//! use mocap_drivers::opengloves::{encode_line, parse_line, Frame, button, MAX_ENCODED_LINE};
//!
//! let mut line = [0u8; MAX_ENCODED_LINE];
//! let n = encode_line(&[0, 3100, 2900, 120, 0], None, [2047, 2047], 2154, button::TRIGGER | button::GRAB, &mut line);
//! assert_eq!(&line[..n], b"A0B3100C2900D120E0F2047G2047P2154IL\n");
//!
//! let mut frame = Frame::default();
//! parse_line(&line[..n - 1], 4095, &mut frame).unwrap();
//! assert_eq!(frame.curl[1], Some(3100));
//! assert!(frame.pressed(button::GRAB));
//! ```

pub mod codec;
pub mod decoder;
pub mod driver;
pub mod emulator;

/// The firmware's serial rate (8N1).
pub const BAUD: u32 = 115_200;

pub use codec::{
    button, encode_command, encode_commands, encode_info, encode_line, parse_line, Frame,
    HostCommand, Info, Key, LineError, ANALOG_MAX_AVR, ANALOG_MAX_ESP32, DEFAULT_FULL_SCALE,
    FORCE_FEEDBACK_MAX, HAPTIC_MAX, MAX_COMMAND, MAX_ENCODED_LINE, MAX_INFO_LINE,
};
pub use decoder::{LineDecoder, LineStats, MAX_LINE};
pub use driver::{OpenGlovesDriver, OpenGlovesStats, KICK_INTERVAL, MAX_DRAIN_READS, READ_BUF};
pub use emulator::{EmuFrame, EmulatorConfig, EmulatorStats, GloveEmulator, SpecialCommand};
