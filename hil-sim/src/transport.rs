//! Byte transports between the plant simulator and the firmware: in-process (the firmware
//! library linked in), TCP (QEMU's serial chardev) and a serial port (a real board or a pty).

use plantlab_firmware::app::{App, CycleCounter};
use std::io::{ErrorKind, Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

/// Errors of the link to the firmware.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// An I/O error on the transport.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The serial port could not be opened.
    #[error("cannot open serial port `{port}`: {source}")]
    SerialOpen {
        /// The port path.
        port: String,
        /// Cause.
        source: serialport::Error,
    },
    /// The QEMU executable is not installed.
    #[error(
        "`{program}` not found: install QEMU for ARM, e.g. `sudo apt-get install qemu-system-arm` \
         (Debian/Ubuntu), or set PLANTLAB_QEMU to its path"
    )]
    QemuMissing {
        /// The program looked for.
        program: String,
    },
    /// QEMU started but stopped before the firmware connected.
    #[error("QEMU exited ({status}) before the firmware connected: {stderr}")]
    QemuExited {
        /// Exit status.
        status: String,
        /// What QEMU printed.
        stderr: String,
    },
    /// The MCU firmware image could not be built or found.
    #[error("firmware image: {0}")]
    Firmware(String),
    /// The firmware speaks another protocol.
    #[error(
        "protocol mismatch: firmware `{build}` speaks protocol v{firmware_version} \
         (schema {firmware_schema:08x}), this host speaks v{host_version} (schema \
         {host_schema:08x}); rebuild the firmware from this source"
    )]
    VersionMismatch {
        /// Firmware build name.
        build: String,
        /// Firmware protocol version.
        firmware_version: u16,
        /// Firmware schema hash.
        firmware_schema: u32,
        /// Host protocol version.
        host_version: u16,
        /// Host schema hash.
        host_schema: u32,
    },
    /// The firmware refused the configuration.
    #[error("firmware refused the configuration ({code:?}): field `{field}` = {value}")]
    Configuration {
        /// Error code the firmware gave.
        code: plantlab_shared::ErrorCode,
        /// Offending field.
        field: String,
        /// Offending value.
        value: f32,
    },
    /// No answer within the time allowed.
    #[error("no {what} from the firmware within {waited:?} over {transport}")]
    Timeout {
        /// What was awaited.
        what: &'static str,
        /// How long.
        waited: Duration,
        /// Which transport.
        transport: String,
    },
}

/// A byte pipe to the firmware.
pub trait Transport {
    /// Write all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError>;
    /// Read bytes into `buf`, waiting until at least one arrives or `deadline` passes
    /// (then `Ok(0)`).
    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> Result<usize, LinkError>;
    /// Human-readable name, e.g. `tcp 127.0.0.1:4000`.
    fn describe(&self) -> String;
}

/// Cycle counter of the in-process firmware: host nanoseconds (wrapping `u32`).
#[derive(Debug, Clone, Copy)]
pub struct HostClock {
    origin: Instant,
}

impl Default for HostClock {
    fn default() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl CycleCounter for HostClock {
    fn now(&mut self) -> u32 {
        self.origin.elapsed().as_nanos() as u32
    }

    fn since(&mut self, start: u32) -> u32 {
        self.now().wrapping_sub(start)
    }

    fn clock_hz(&self) -> u32 {
        0
    }
}

/// The firmware library running in this process: every byte sent is handled at once and the
/// answers are ready for the next `recv`.
pub struct InProcess {
    app: App<HostClock>,
    pending: Vec<u8>,
    read_pos: usize,
    origin: Instant,
}

/// Build name of the in-process firmware.
pub const INPROC_BUILD: &str = concat!("plantlab-fw-inproc ", env!("CARGO_PKG_VERSION"));

impl Default for InProcess {
    fn default() -> Self {
        Self::new()
    }
}

impl InProcess {
    /// A freshly booted in-process firmware (its Hello is already waiting).
    pub fn new() -> Self {
        let mut t = Self {
            app: App::new(INPROC_BUILD, HostClock::default()),
            pending: Vec::with_capacity(256),
            read_pos: 0,
            origin: Instant::now(),
        };
        let now = t.now_ms();
        // Writing into a Vec cannot fail.
        let _ = t.app.start(now, &mut t.pending);
        t
    }

    fn now_ms(&self) -> u32 {
        self.origin.elapsed().as_millis() as u32
    }
}

impl Transport for InProcess {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        if self.read_pos == self.pending.len() {
            self.pending.clear();
            self.read_pos = 0;
        }
        let now = self.now_ms();
        // Writing into a Vec cannot fail.
        let _ = self.app.on_bytes(bytes, now, &mut self.pending);
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], _deadline: Instant) -> Result<usize, LinkError> {
        if self.read_pos == self.pending.len() {
            let now = self.now_ms();
            let _ = self.app.poll(now, &mut self.pending);
        }
        let available = &self.pending[self.read_pos..];
        let n = available.len().min(buf.len());
        buf[..n].copy_from_slice(&available[..n]);
        self.read_pos += n;
        Ok(n)
    }

    fn describe(&self) -> String {
        "in-process".to_string()
    }
}

/// A byte stream whose reads can wait a bounded time: a TCP socket or a serial port.
pub trait TimedStream: Read + Write {
    /// What kind of stream this is, for messages (`tcp`, `serial`).
    const KIND: &'static str;
    /// A read of 0 bytes means the peer closed the stream (TCP), not that nothing came.
    const ZERO_READ_IS_EOF: bool;
    /// Let the next read wait at most `wait` (non-zero).
    fn set_read_wait(&mut self, wait: Duration) -> std::io::Result<()>;
}

impl TimedStream for TcpStream {
    const KIND: &'static str = "tcp";
    const ZERO_READ_IS_EOF: bool = true;

    fn set_read_wait(&mut self, wait: Duration) -> std::io::Result<()> {
        self.set_read_timeout(Some(wait))
    }
}

impl TimedStream for Box<dyn serialport::SerialPort> {
    const KIND: &'static str = "serial";
    const ZERO_READ_IS_EOF: bool = false;

    fn set_read_wait(&mut self, wait: Duration) -> std::io::Result<()> {
        self.set_timeout(wait).map_err(std::io::Error::from)
    }
}

/// A [`Transport`] over a [`TimedStream`].
pub struct StreamTransport<S> {
    stream: S,
    /// The peer address or port path, for messages.
    peer: String,
}

/// A TCP connection to the firmware's serial port (QEMU `-serial tcp:…`).
pub type TcpTransport = StreamTransport<TcpStream>;

/// A serial port: a real board's virtual COM port, or QEMU's `-serial pty`.
pub type SerialTransport = StreamTransport<Box<dyn serialport::SerialPort>>;

impl TcpTransport {
    /// Connect to a listening QEMU (`-serial tcp:ADDR,server=on,wait=on,nodelay=on`).
    pub fn connect(addr: &str, timeout: Duration) -> Result<Self, LinkError> {
        let io = |source| LinkError::Io {
            what: format!("cannot connect to {addr}"),
            source,
        };
        let mut last = None;
        let deadline = Instant::now() + timeout;
        let addrs: Vec<_> = std::net::ToSocketAddrs::to_socket_addrs(addr)
            .map_err(io)?
            .collect();
        while Instant::now() < deadline {
            for a in &addrs {
                match TcpStream::connect_timeout(a, Duration::from_millis(500)) {
                    Ok(s) => return Self::from_stream(s),
                    Err(e) => last = Some(e),
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Err(io(last.unwrap_or_else(|| ErrorKind::TimedOut.into())))
    }

    /// Wrap an accepted stream (QEMU in client mode connected to us).
    pub fn from_stream(stream: TcpStream) -> Result<Self, LinkError> {
        let peer = stream
            .peer_addr()
            .map(|a| a.to_string())
            .unwrap_or_else(|_| "?".into());
        stream.set_nodelay(true).map_err(|source| LinkError::Io {
            what: "cannot set TCP_NODELAY".into(),
            source,
        })?;
        Ok(Self { stream, peer })
    }
}

impl SerialTransport {
    /// Open `path` at `baud` bit/s, 8N1.
    pub fn open(path: &str, baud: u32) -> Result<Self, LinkError> {
        let stream = serialport::new(path, baud)
            .timeout(Duration::from_millis(100))
            .open()
            .map_err(|source| LinkError::SerialOpen {
                port: path.to_string(),
                source,
            })?;
        Ok(Self {
            stream,
            peer: path.to_string(),
        })
    }
}

impl<S: TimedStream> Transport for StreamTransport<S> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.stream
            .write_all(bytes)
            .map_err(|source| LinkError::Io {
                what: format!("send to {}", self.peer),
                source,
            })
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> Result<usize, LinkError> {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(0);
        }
        let _ = self.stream.set_read_wait(left);
        let closed = || LinkError::Io {
            what: format!("receive from {}", self.peer),
            source: ErrorKind::UnexpectedEof.into(),
        };
        match self.stream.read(buf) {
            Ok(0) if S::ZERO_READ_IS_EOF => Err(closed()),
            Ok(n) => Ok(n),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => Ok(0),
            Err(source) => Err(LinkError::Io {
                what: format!("receive from {}", self.peer),
                source,
            }),
        }
    }

    fn describe(&self) -> String {
        format!("{} {}", S::KIND, self.peer)
    }
}

/// Test fault: flips one byte of a sent frame at a seeded rate, to exercise the bad-frame path.
pub struct Corrupting<T> {
    inner: T,
    /// Probability that a sent frame is corrupted.
    pub rate: f64,
    rng: rand_chacha::ChaCha8Rng,
    /// Frames corrupted so far.
    pub corrupted: u64,
}

impl<T: Transport> Corrupting<T> {
    /// Corrupt each sent frame with probability `rate`, drawn from stream `seed`.
    pub fn new(inner: T, rate: f64, seed: u64) -> Self {
        use rand::SeedableRng;
        Self {
            inner,
            rate,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            corrupted: 0,
        }
    }
}

impl<T: Transport> Transport for Corrupting<T> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        use rand::Rng;
        if bytes.len() > 1 && self.rng.gen_bool(self.rate.clamp(0.0, 1.0)) {
            let mut copy = bytes.to_vec();
            let i = self.rng.gen_range(0..copy.len() - 1);
            let byte = copy[i];
            let flipped = byte ^ self.rng.gen_range(1..=255u8);
            // Never create a delimiter: the frame stays one frame, with a bad byte.
            copy[i] = match flipped {
                0 if byte != 0xff => !byte,
                0 => 0x55,
                _ => flipped,
            };
            self.corrupted += 1;
            return self.inner.send(&copy);
        }
        self.inner.send(bytes)
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> Result<usize, LinkError> {
        self.inner.recv(buf, deadline)
    }

    fn describe(&self) -> String {
        format!(
            "{} (corrupting {:.1} %)",
            self.inner.describe(),
            self.rate * 100.0
        )
    }
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        (**self).send(bytes)
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> Result<usize, LinkError> {
        (**self).recv(buf, deadline)
    }

    fn describe(&self) -> String {
        (**self).describe()
    }
}
