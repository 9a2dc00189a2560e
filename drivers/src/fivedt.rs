//! 5DT Data Glove 5/14 Ultra over USB HID: the product-id bit field, the 64-byte input report (pure decoder and device-side encoder) and the host driver.
//!
//! **Identification.** Vendor id [`VENDOR_ID`]; the product id is a bit field ([`identify`],
//! [`product_id`]): bit0 = left hand, bit4 = 5-sensor glove, bits 1–2 = wireless port
//! (0x2 = A, 0x6 = B, wired otherwise). Source: VRPN `vrpn_Analog_5dtUSB.C`, the 5DT SDK header.
//!
//! **Report.** [`REPORT_LEN`] bytes, no report id, big-endian 16-bit words from offset 0, values
//! 12-bit ([`FULL_SCALE`]). Observed DG5 layout (a real capture is in the tests):
//!
//! | Offset | Field |
//! |---|---|
//! | 0, 6, 12, 18, 24 | thumb, index, middle, ring, little: each group is value, value again, 0x0000 |
//! | 30 | status word (0x0002 in the capture) |
//! | 32 | 0x0000 |
//! | 34 | ASCII serial number, then `FF FF`, then zero padding |
//!
//! The 14-sensor glove sends words 0..13 in the SDK's sensor order (VRPN reads words 0..13); no
//! capture of it is public, so [`decode_report`] checks only the value range there, and
//! [`encode_report`] writes status and serial like the DG5 (status at word 14, serial at 34).
//!
//! **Framing decisions.** HID is message based: every read is one input report. The driver
//! accepts a read of exactly 64 bytes; a 65-byte read whose first byte is 0 (a backend that
//! prepends the unnumbered report id 0) is decoded without that byte; a read that is a whole
//! multiple of 64 bytes (a recording that coalesced reports) is decoded as that many reports.
//! Anything else is rejected whole as [`GloveEvent::Garbage`] and counted, and the next read
//! decodes normally. Values are raw counts: sensors can be inverted and use only part of the
//! span, so calibration belongs to the daemon, not here.

use crate::transport::wall_ns;
use std::fmt;
use std::time::Duration;

use crate::glove::{
    GloveDriver, GloveError, GloveEvent, GloveInfo, GloveModel, GloveSample, Hand, MAX_SENSORS,
};
use crate::transport::Transport;

/// USB vendor id of every 5DT Ultra glove.
pub const VENDOR_ID: u16 = 0x5D70;
/// Length of an input report (no report id).
pub const REPORT_LEN: usize = 64;
/// Report rate of both the DG5 and the DG14 Ultra, Hz.
pub const RATE_HZ: f32 = 75.0;
/// Largest sensor count (12-bit sensors).
pub const FULL_SCALE: u16 = 4095;
/// Offset of the ASCII serial number in a report.
pub const SERIAL_OFFSET: usize = 34;
/// Longest serial [`encode_report`] writes (room is left for the `FF FF` terminator).
pub const MAX_SERIAL_LEN: usize = REPORT_LEN - SERIAL_OFFSET - 2;
/// The status word of the captured report, written by [`encode_report`].
pub const STATUS_OK: u16 = 0x0002;

/// Product-id bit: left hand.
const LEFT_BIT: u16 = 0x0001;
/// Product-id bit: 5-sensor glove.
const DG5_BIT: u16 = 0x0010;
/// Product-id bits of the wireless port.
const PORT_MASK: u16 = 0x0006;
/// Port bits of wireless port A.
const PORT_A: u16 = 0x0002;
/// Port bits of wireless port B.
const PORT_B: u16 = 0x0006;

/// Words per DG5 finger group (value, value again, 0x0000).
const DG5_STRIDE: usize = 3;

/// Port bits of the product id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Link {
    /// USB cable (port bits neither A nor B).
    Wired,
    /// Wireless kit, port A (bits 1–2 = 0x2).
    WirelessA,
    /// Wireless kit, port B (bits 1–2 = 0x6).
    WirelessB,
}

impl Link {
    /// `"wired"`, `"wireless-a"` or `"wireless-b"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Link::Wired => "wired",
            Link::WirelessA => "wireless-a",
            Link::WirelessB => "wireless-b",
        }
    }
}

impl fmt::Display for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Decode the product-id bit field: bit0 = left hand, bit4 = 5-sensor glove, bits1-2 wireless port (0x2 = A, 0x6 = B).
///
/// Port bits 0x4 alone are not in the vendor's list; they decode as [`Link::Wired`] (so
/// 0x0014/0x0015 do not round-trip through [`product_id`]). Bits above bit4 are ignored.
pub fn identify(product_id: u16) -> (GloveModel, Hand, Link) {
    let model = if product_id & DG5_BIT != 0 {
        GloveModel::FiveDt5
    } else {
        GloveModel::FiveDt14
    };
    let hand = if product_id & LEFT_BIT != 0 {
        Hand::Left
    } else {
        Hand::Right
    };
    let link = match product_id & PORT_MASK {
        PORT_A => Link::WirelessA,
        PORT_B => Link::WirelessB,
        _ => Link::Wired,
    };
    (model, hand, link)
}

/// The product id a glove of this model/hand/link reports (inverse of identify).
///
/// Every model other than [`GloveModel::FiveDt5`] gets the 14-sensor bit pattern.
pub fn product_id(model: GloveModel, hand: Hand, link: Link) -> u16 {
    let mut pid = match link {
        Link::Wired => 0,
        Link::WirelessA => PORT_A,
        Link::WirelessB => PORT_B,
    };
    if model == GloveModel::FiveDt5 {
        pid |= DG5_BIT;
    }
    if hand == Hand::Left {
        pid |= LEFT_BIT;
    }
    pid
}

/// True when `product_id` is a glove of `model` on `hand` (any hand when `None`), on any link:
/// the filter for [`crate::hid::HidTransport::open_first`] behind `--glove 5dt14:auto`.
pub fn pid_matches(product_id: u16, model: GloveModel, hand: Option<Hand>) -> bool {
    let (m, h, _) = identify(product_id);
    m == model && hand.is_none_or(|want| want == h)
}

/// Why a report was rejected. Every variant is counted by [`FiveDtDriver`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// The report is not [`REPORT_LEN`] bytes long.
    #[error("report of {len} bytes, expected {REPORT_LEN}")]
    WrongLength {
        /// Its length.
        len: usize,
    },
    /// A sensor word is above [`FULL_SCALE`] (VRPN reads the words as signed, so this also
    /// catches negative ones).
    #[error("word {word} holds {value}, above {FULL_SCALE}")]
    OutOfRange {
        /// Word index in the report.
        word: usize,
        /// The value.
        value: u16,
    },
    /// A DG5 group's two copies of the value differ.
    #[error("sensor {sensor}: duplicated words differ ({first} vs {second})")]
    DuplicateMismatch {
        /// Sensor index (0 = thumb .. 4 = little).
        sensor: usize,
        /// The first copy.
        first: u16,
        /// The second copy.
        second: u16,
    },
    /// A DG5 group's zero word is not zero.
    #[error("word {word} should be 0 but holds {value:#06x}")]
    NonZeroPad {
        /// Word index in the report.
        word: usize,
        /// The value.
        value: u16,
    },
    /// The model is not a 5DT Ultra glove.
    #[error("{0} is not a 5DT Ultra glove")]
    UnsupportedModel(GloveModel),
}

/// Big-endian word `i` of a report at least `2 * i + 2` bytes long.
fn word(report: &[u8], i: usize) -> u16 {
    u16::from_be_bytes([report[2 * i], report[2 * i + 1]])
}

fn put_word(out: &mut [u8; REPORT_LEN], i: usize, value: u16) {
    out[2 * i..2 * i + 2].copy_from_slice(&value.to_be_bytes());
}

/// Number of sensors of a 5DT model, `None` for other models.
fn sensor_count(model: GloveModel) -> Option<usize> {
    match model {
        GloveModel::FiveDt5 => Some(5),
        GloveModel::FiveDt14 => Some(14),
        _ => None,
    }
}

/// Pure, allocation-free: decode one 64-byte input report (no report id) into `out` (values in the model's sensor order from glove.rs: 5dt5 = words 0,3,6,9,12; 5dt14 = words 0..13), setting out.model, n, present, full_scale = 4095, device_t_us = None. Does not touch out.seq.
///
/// The DG5 groups are checked (both copies equal, zero word zero); the status word, word 16 and
/// the serial are not, since their meaning is only observed. `out` is left unchanged on error,
/// and `values[n..]` are set to 0 on success.
pub fn decode_report(
    report: &[u8],
    model: GloveModel,
    out: &mut GloveSample,
) -> Result<(), ReportError> {
    if report.len() != REPORT_LEN {
        return Err(ReportError::WrongLength { len: report.len() });
    }
    let n = sensor_count(model).ok_or(ReportError::UnsupportedModel(model))?;
    let mut values = [0u16; MAX_SENSORS];
    for (i, v) in values[..n].iter_mut().enumerate() {
        let w = if model == GloveModel::FiveDt5 {
            i * DG5_STRIDE
        } else {
            i
        };
        let value = word(report, w);
        if value > FULL_SCALE {
            return Err(ReportError::OutOfRange { word: w, value });
        }
        if model == GloveModel::FiveDt5 {
            let second = word(report, w + 1);
            if second != value {
                return Err(ReportError::DuplicateMismatch {
                    sensor: i,
                    first: value,
                    second,
                });
            }
            let pad = word(report, w + 2);
            if pad != 0 {
                return Err(ReportError::NonZeroPad {
                    word: w + 2,
                    value: pad,
                });
            }
        }
        *v = value;
    }
    out.model = model;
    out.n = n as u8;
    out.values = values;
    out.present = (1u32 << n) - 1;
    out.full_scale = FULL_SCALE;
    out.device_t_us = None;
    Ok(())
}

/// The ASCII serial number in a report (offset 34 up to the FF FF / 0 padding), if printable.
///
/// Takes a report without report id; surrounding spaces are trimmed. `None` when the field is
/// empty, the report is too short, or a byte before the terminator is not printable ASCII.
pub fn serial_of(report: &[u8]) -> Option<&str> {
    let field = report.get(SERIAL_OFFSET..REPORT_LEN.min(report.len()))?;
    let end = field
        .iter()
        .position(|&b| b == 0xFF || b == 0)
        .unwrap_or(field.len());
    let text = &field[..end];
    if !text.iter().all(|b| (0x20..=0x7E).contains(b)) {
        return None;
    }
    let text = std::str::from_utf8(text).ok()?.trim();
    (!text.is_empty()).then_some(text)
}

/// Device side (for the synth and tests): write the 64-byte report a glove of `model` sends for `values` (model's sensor order, 12-bit), with status word 0x0002 and the ASCII `serial`, exactly in the layout of the reference (DG5: each of the five 6-byte groups is value, value, 0x0000; then status, 0x0000, serial, FF FF, zero padding). For 5dt14 write words 0..13 = values, words 14,15 = status and 0, serial at 34 likewise.
///
/// Missing values are 0, extra ones are ignored, values above [`FULL_SCALE`] are clamped. The
/// serial is cut to [`MAX_SERIAL_LEN`] bytes and bytes that are not printable ASCII become `?`.
/// For a model that is not a 5DT glove, `out` is all zeros.
pub fn encode_report(model: GloveModel, values: &[u16], serial: &str, out: &mut [u8; REPORT_LEN]) {
    out.fill(0);
    let Some(n) = sensor_count(model) else {
        return;
    };
    let value = |i: usize| values.get(i).copied().unwrap_or(0).min(FULL_SCALE);
    if model == GloveModel::FiveDt5 {
        for i in 0..n {
            put_word(out, i * DG5_STRIDE, value(i));
            put_word(out, i * DG5_STRIDE + 1, value(i));
        }
        put_word(out, n * DG5_STRIDE, STATUS_OK);
    } else {
        for i in 0..n {
            put_word(out, i, value(i));
        }
        put_word(out, n, STATUS_OK);
    }
    let serial = serial.as_bytes();
    let len = serial.len().min(MAX_SERIAL_LEN);
    for (dst, &c) in out[SERIAL_OFFSET..].iter_mut().zip(&serial[..len]) {
        *dst = if (0x20..=0x7E).contains(&c) { c } else { b'?' };
    }
    out[SERIAL_OFFSET + len] = 0xFF;
    out[SERIAL_OFFSET + len + 1] = 0xFF;
}

/// Size of the driver's read buffer: 16 reports, so a replay chunk of coalesced reports that is
/// longer than the buffer still splits on report boundaries.
pub const READ_BUF: usize = 16 * REPORT_LEN;

/// Most reads one live poll makes while draining (the kernel's hidraw queue holds 64 reports).
pub const MAX_DRAIN_READS: usize = 256;

/// Rejected reports (or reads), by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BadReports {
    /// Reads that were not one 64-byte report, a 65-byte read with report id 0, or a whole
    /// number of reports.
    pub wrong_length: u64,
    /// Reports with a sensor word above 4095.
    pub out_of_range: u64,
    /// DG5 reports whose duplicated words differ.
    pub duplicate_mismatch: u64,
    /// DG5 reports whose zero words are not zero.
    pub nonzero_pad: u64,
}

impl BadReports {
    /// All rejected reports.
    pub fn total(&self) -> u64 {
        self.wrong_length + self.out_of_range + self.duplicate_mismatch + self.nonzero_pad
    }
}

/// Counters kept by [`FiveDtDriver`]. `reports == samples + bad_reports.total()`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FiveDtStats {
    /// Transport reads that returned data.
    pub reads: u64,
    /// Reports examined (a read rejected for its length counts as one).
    pub reports: u64,
    /// Good reports decoded (the next sample's `seq`).
    pub samples: u64,
    /// Samples decoded but not handed out because a newer one came in the same live poll.
    pub skipped: u64,
    /// 65-byte reads with a leading report id 0 (decoded without it).
    pub prefixed_reads: u64,
    /// Reads holding more than one report (decoded one by one).
    pub multi_report_reads: u64,
    /// Bytes rejected as garbage.
    pub garbage_bytes: u64,
    /// Rejected reports by reason.
    pub bad_reports: BadReports,
    /// Why the most recent bad report was rejected.
    pub last_error: Option<ReportError>,
}

/// Everything but the transport and the read buffer, so reports can be handled while the buffer
/// is borrowed.
struct Core {
    model: GloveModel,
    hand: Option<Hand>,
    live: bool,
    /// The newest good sample.
    sample: GloveSample,
    info: Option<GloveInfo>,
    stats: FiveDtStats,
    /// Good reports decoded in the current live poll, and the rx time of the newest.
    fresh: u64,
    fresh_rx: u64,
}

impl Core {
    fn reject(&mut self, len: usize, err: ReportError, emit: &mut dyn FnMut(GloveEvent<'_>)) {
        let bad = &mut self.stats.bad_reports;
        match err {
            ReportError::WrongLength { .. } | ReportError::UnsupportedModel(_) => {
                bad.wrong_length += 1
            }
            ReportError::OutOfRange { .. } => bad.out_of_range += 1,
            ReportError::DuplicateMismatch { .. } => bad.duplicate_mismatch += 1,
            ReportError::NonZeroPad { .. } => bad.nonzero_pad += 1,
        }
        self.stats.last_error = Some(err);
        self.stats.garbage_bytes += len as u64;
        emit(GloveEvent::Garbage(len));
    }

    /// One transport read: split into reports (see the module docs) and decode each.
    fn on_read(&mut self, data: &[u8], rx_ns: u64, emit: &mut dyn FnMut(GloveEvent<'_>)) {
        let reports = if data.len() == REPORT_LEN + 1 && data[0] == 0 {
            self.stats.prefixed_reads += 1;
            &data[1..]
        } else {
            data
        };
        if reports.is_empty() || reports.len() % REPORT_LEN != 0 {
            self.stats.reports += 1;
            let err = ReportError::WrongLength { len: data.len() };
            self.reject(data.len(), err, emit);
            return;
        }
        if reports.len() > REPORT_LEN {
            self.stats.multi_report_reads += 1;
        }
        for report in reports.chunks_exact(REPORT_LEN) {
            self.on_report(report, rx_ns, emit);
        }
    }

    fn on_report(&mut self, report: &[u8], rx_ns: u64, emit: &mut dyn FnMut(GloveEvent<'_>)) {
        self.stats.reports += 1;
        if let Err(e) = decode_report(report, self.model, &mut self.sample) {
            self.reject(report.len(), e, emit);
            return;
        }
        self.sample.seq = self.stats.samples;
        self.stats.samples += 1;
        if self.info.is_none() {
            // The only allocation of the driver: once, for the first good report.
            let info = self.info.insert(GloveInfo {
                model: self.model,
                hand: self.hand,
                serial: serial_of(report).map(str::to_owned),
                version: None,
                full_scale: FULL_SCALE,
            });
            emit(GloveEvent::Info(info));
        }
        if self.live {
            self.fresh += 1;
            self.fresh_rx = rx_ns;
        } else {
            emit(GloveEvent::Sample {
                sample: &self.sample,
                rx_time_ns: rx_ns,
                skipped: 0,
            });
        }
    }

    /// Live mode, end of a poll: hand out the newest sample of the poll.
    fn flush(&mut self, emit: &mut dyn FnMut(GloveEvent<'_>)) {
        if self.fresh == 0 {
            return;
        }
        let skipped = self.fresh - 1;
        self.stats.skipped += skipped;
        self.fresh = 0;
        emit(GloveEvent::Sample {
            sample: &self.sample,
            rx_time_ns: self.fresh_rx,
            skipped,
        });
    }
}

/// Host side of a 5DT Ultra glove over any [`Transport`] (HID live, replay in tests). Allocates
/// only the serial of its [`GloveInfo`], once.
pub struct FiveDtDriver<T: Transport> {
    transport: T,
    buf: [u8; READ_BUF],
    core: Core,
}

impl<T: Transport> fmt::Debug for FiveDtDriver<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("FiveDtDriver")
            .field("model", &self.core.model)
            .field("hand", &self.core.hand)
            .field("live", &self.core.live)
            .field("info", &self.core.info)
            .field("stats", &self.core.stats)
            .finish_non_exhaustive()
    }
}

impl<T: Transport> FiveDtDriver<T> {
    /// `live`: drain to the newest report each poll (emit Raw for every report, Sample only for the newest with `skipped` = number of older ones); not live (replay): emit a Sample for every report.
    ///
    /// `hand` goes into [`GloveInfo::hand`] (take it from [`identify`] of the product id). A
    /// `model` that is not a 5DT glove makes every `poll` fail with [`GloveError::Unsupported`].
    pub fn new(transport: T, model: GloveModel, hand: Option<Hand>, live: bool) -> Self {
        let sample = GloveSample::new(model, FULL_SCALE);
        Self {
            transport,
            buf: [0; READ_BUF],
            core: Core {
                model,
                hand,
                live,
                sample,
                info: None,
                stats: FiveDtStats::default(),
                fresh: 0,
                fresh_rx: 0,
            },
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> &FiveDtStats {
        &self.core.stats
    }

    /// The hand given to [`FiveDtDriver::new`].
    pub fn hand(&self) -> Option<Hand> {
        self.core.hand
    }

    /// True when draining to the newest report.
    pub fn is_live(&self) -> bool {
        self.core.live
    }

    /// The transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// Gives the transport back.
    pub fn into_transport(self) -> T {
        self.transport
    }
}

impl<T: Transport> GloveDriver for FiveDtDriver<T> {
    fn model(&self) -> GloveModel {
        self.core.model
    }

    fn info(&self) -> Option<&GloveInfo> {
        self.core.info.as_ref()
    }

    /// Reads once, waiting at most `timeout`; live, then reads with a zero timeout until nothing
    /// is queued (at most [`MAX_DRAIN_READS`] reads). Every read goes out as `Raw` first. When the
    /// transport fails mid-drain, the newest sample already read is handed out before the error.
    fn poll(
        &mut self,
        timeout: Duration,
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) -> Result<(), GloveError> {
        let Self {
            transport,
            buf,
            core,
        } = self;
        if sensor_count(core.model).is_none() {
            return Err(GloveError::Unsupported(format!(
                "{} is not a 5DT Ultra glove",
                core.model
            )));
        }
        let mut wait = timeout;
        let mut result = Ok(());
        for _ in 0..MAX_DRAIN_READS {
            let n = match transport.read(&mut buf[..], wait) {
                Ok(0) => break,
                Ok(n) => n.min(READ_BUF),
                Err(e) => {
                    result = Err(e.into());
                    break;
                }
            };
            let rx_ns = transport.rx_time_ns().unwrap_or_else(wall_ns);
            core.stats.reads += 1;
            let data = &buf[..n];
            emit(GloveEvent::Raw {
                bytes: data,
                rx_time_ns: rx_ns,
            });
            core.on_read(data, rx_ns, emit);
            if !core.live {
                break;
            }
            wait = Duration::ZERO;
        }
        core.flush(emit);
        result
    }
}

#[cfg(test)]
mod tests;
