//! Byte transports the drivers run over: a small `Transport` trait, a serial port backend and a replay backend for tests.

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

/// The host's wall clock, ns since the UNIX epoch (0 before it): how drivers, the daemon and the tests stamp the
/// receive time of bytes a live transport read (see [`Transport::rx_time_ns`]).
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A bidirectional byte link to a device.
///
/// **API boundary:** drivers see devices only through this trait; port settings belong in the
/// constructors of the implementations.
pub trait Transport: Send {
    /// Read whatever bytes are available into `buf`, waiting at most `timeout` for the first byte.
    ///
    /// `Ok(0)` means the timeout passed with no data. `Err(TransportError::Disconnected)` when the
    /// device is gone.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError>;

    /// Write all of `data`.
    fn write(&mut self, data: &[u8]) -> Result<(), TransportError>;

    /// Host receive time (ns since UNIX epoch) of the bytes returned by the last read, if the
    /// transport knows it (live transports return `None` and the caller stamps).
    fn rx_time_ns(&self) -> Option<u64> {
        None
    }
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        (**self).read(buf, timeout)
    }
    fn write(&mut self, data: &[u8]) -> Result<(), TransportError> {
        (**self).write(data)
    }
    fn rx_time_ns(&self) -> Option<u64> {
        (**self).rx_time_ns()
    }
}

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// The device is gone (unplugged, hung up, EOF, EIO, or a replay that ran out).
    #[error("device disconnected")]
    Disconnected,
    /// The port could not be opened or configured.
    #[error("cannot open serial port {path}")]
    Open {
        /// The port path.
        path: String,
        /// The underlying error.
        source: serialport::Error,
    },
    /// A write could not complete within the write timeout.
    #[error("write timed out")]
    WriteTimeout,
    /// Any other I/O error.
    #[error("serial I/O error")]
    Io(#[source] io::Error),
}

impl TransportError {
    /// True when the device is gone and the transport must be reopened.
    pub fn is_disconnected(&self) -> bool {
        matches!(self, TransportError::Disconnected)
    }
}

/// How long a single write may block before [`TransportError::WriteTimeout`].
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// After this many consecutive zero-byte reads on a port that `poll` reported readable, the
/// port is considered hung up.
const MAX_ZERO_READS: u32 = 3;

/// A serial port (USB CDC-ACM or a UART) through `serialport`'s POSIX backend.
pub struct SerialTransport {
    port: TTYPort,
    zero_reads: u32,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("port", &self.port.name())
            .finish()
    }
}

impl SerialTransport {
    /// Open `path` at `baud`, 8N1, no flow control, exclusive access.
    pub fn open(path: &str, baud: u32) -> Result<Self, TransportError> {
        let builder = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(100));
        let port = TTYPort::open(&builder).map_err(|source| TransportError::Open {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self::from_tty(port))
    }

    /// Wrap an already open port (for example one end of `TTYPort::pair()` in tests).
    pub fn from_tty(port: TTYPort) -> Self {
        Self {
            port,
            zero_reads: 0,
        }
    }

    /// The underlying port.
    pub fn port(&self) -> &TTYPort {
        &self.port
    }

    /// Reads bytes still queued on a port that reported a hang-up (0 when none are).
    fn drain_pending(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        use serialport::SerialPort;
        use std::io::Read;
        use std::os::fd::{AsRawFd, FromRawFd};
        if self.port.bytes_to_read().unwrap_or(0) == 0 {
            return Ok(0);
        }
        // SAFETY: the descriptor belongs to `self.port`, which outlives this borrowed `File`;
        // `ManuallyDrop` keeps the `File` from closing it. Bytes are queued, so the read does not block.
        let file = std::mem::ManuallyDrop::new(unsafe {
            std::fs::File::from_raw_fd(self.port.as_raw_fd())
        });
        (&*file).read(buf)
    }
}

/// Maps an I/O error of a serial port to a transport error. `serialport` drops the OS error
/// code, so EIO and hang-ups arrive as `Other` or `BrokenPipe`.
fn map_io(e: io::Error) -> TransportError {
    use io::ErrorKind as K;
    match e.kind() {
        K::BrokenPipe
        | K::Other
        | K::NotFound
        | K::NotConnected
        | K::ConnectionReset
        | K::ConnectionAborted
        | K::UnexpectedEof => TransportError::Disconnected,
        _ => TransportError::Io(e),
    }
}

impl Transport for SerialTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        if buf.is_empty() {
            return Ok(0);
        }
        // Storing the timeout cannot fail on POSIX.
        let _ = self.port.set_timeout(timeout);
        match self.port.read(buf) {
            Ok(0) => {
                // poll() said readable, read() said EOF: a hung-up port.
                self.zero_reads += 1;
                if self.zero_reads >= MAX_ZERO_READS {
                    Err(TransportError::Disconnected)
                } else {
                    Ok(0)
                }
            }
            Ok(n) => {
                self.zero_reads = 0;
                Ok(n)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::WouldBlock
                        | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => {
                let err = map_io(e);
                // serialport reports a hang-up before the bytes still queued on the port: hand those
                // out first, so a suit unplugged mid-stream loses nothing it had already sent.
                if err.is_disconnected() {
                    if let Ok(n) = self.drain_pending(buf) {
                        if n > 0 {
                            return Ok(n);
                        }
                    }
                }
                Err(err)
            }
        }
    }

    fn write(&mut self, mut data: &[u8]) -> Result<(), TransportError> {
        let deadline = Instant::now() + WRITE_TIMEOUT;
        while !data.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(TransportError::WriteTimeout);
            }
            let _ = self.port.set_timeout(left);
            match self.port.write(data) {
                Ok(0) => return Err(TransportError::Disconnected),
                Ok(n) => data = &data[n..],
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                    ) => {}
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                    return Err(TransportError::WriteTimeout)
                }
                Err(e) => return Err(map_io(e)),
            }
        }
        Ok(())
    }
}

/// One recorded read: the bytes and when the host received them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplayChunk {
    /// Host receive time, ns since UNIX epoch.
    pub rx_time_ns: u64,
    /// The bytes of that read.
    pub data: Vec<u8>,
}

/// Replays recorded reads, as fast as possible or paced by their receive times, and records
/// everything written to it.
#[derive(Debug, Clone)]
pub struct ReplayTransport {
    chunks: Vec<ReplayChunk>,
    next: usize,
    offset: usize,
    times_known: bool,
    last_rx: Option<u64>,
    realtime: bool,
    /// Wall clock instant and recorded time of the first chunk, set on the first read in realtime mode.
    epoch: Option<(Instant, u64)>,
    writes: Vec<u8>,
}

impl ReplayTransport {
    /// Replay `chunks` in order, as fast as possible. `rx_time_ns()` returns each chunk's time.
    pub fn new(chunks: Vec<ReplayChunk>) -> Self {
        Self {
            chunks,
            next: 0,
            offset: 0,
            times_known: true,
            last_rx: None,
            realtime: false,
            epoch: None,
            writes: Vec::new(),
        }
    }

    /// Split a byte file into reads of `chunk` bytes (at least 1). The chunks carry rx time 0,
    /// which means "unknown": `rx_time_ns()` returns `None` so the caller stamps the reads.
    pub fn from_bytes(bytes: &[u8], chunk: usize) -> Self {
        let chunks = bytes
            .chunks(chunk.max(1))
            .map(|c| ReplayChunk {
                rx_time_ns: 0,
                data: c.to_vec(),
            })
            .collect();
        Self {
            times_known: false,
            ..Self::new(chunks)
        }
    }

    /// Pace the reads by their recorded receive times (relative to the first chunk).
    pub fn realtime(mut self) -> Self {
        self.realtime = true;
        self
    }

    /// Everything the host wrote so far.
    pub fn writes(&self) -> &[u8] {
        &self.writes
    }

    /// True once every chunk has been read.
    pub fn is_exhausted(&self) -> bool {
        self.next >= self.chunks.len()
    }
}

impl Transport for ReplayTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let Some(chunk) = self.chunks.get(self.next) else {
            return Err(TransportError::Disconnected);
        };
        if self.realtime && self.offset == 0 {
            let now = Instant::now();
            let (t0, r0) = *self.epoch.get_or_insert((now, chunk.rx_time_ns));
            let due = t0 + Duration::from_nanos(chunk.rx_time_ns.saturating_sub(r0));
            if due > now {
                let wait = due - now;
                if wait > timeout {
                    std::thread::sleep(timeout);
                    return Ok(0);
                }
                std::thread::sleep(wait);
            }
        }
        let rest = &chunk.data[self.offset..];
        let n = rest.len().min(buf.len());
        buf[..n].copy_from_slice(&rest[..n]);
        self.last_rx = Some(chunk.rx_time_ns);
        self.offset += n;
        if self.offset >= chunk.data.len() {
            self.next += 1;
            self.offset = 0;
        }
        Ok(n)
    }

    fn write(&mut self, data: &[u8]) -> Result<(), TransportError> {
        self.writes.extend_from_slice(data);
        Ok(())
    }

    fn rx_time_ns(&self) -> Option<u64> {
        if self.times_known {
            self.last_rx
        } else {
            None
        }
    }
}
