//! Byte transports between the plant simulator and the firmware: in-process (the firmware
//! library linked in, feature `in-process`), TCP (QEMU's serial chardev) and a serial port (a
//! real board or a pty).

#[cfg(feature = "in-process")]
use plantlab_firmware::app::{App, CycleCounter};
use std::io::{ErrorKind, Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

/// Errors of the link to the firmware.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// An I/O error on the transport.
    #[error("{what}: {error}")]
    Io {
        /// What was being done.
        what: String,
        /// Cause.
        error: std::io::Error,
    },
    /// The serial port could not be opened.
    #[error("cannot open serial port `{port}`: {error}")]
    SerialOpen {
        /// The port path.
        port: String,
        /// Cause.
        error: serialport::Error,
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

#[cfg(feature = "in-process")]
/// Cycle counter of the in-process firmware: host nanoseconds (wrapping `u32`).
#[derive(Debug, Clone, Copy)]
pub struct HostClock {
    origin: Instant,
}

#[cfg(feature = "in-process")]
impl Default for HostClock {
    fn default() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

#[cfg(feature = "in-process")]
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

#[cfg(feature = "in-process")]
/// The firmware library running in this process: every byte sent is handled at once and the
/// answers are ready for the next `recv`.
pub struct InProcess {
    app: App<HostClock>,
    pending: Vec<u8>,
    read_pos: usize,
    origin: Instant,
}

#[cfg(feature = "in-process")]
/// Build name of the in-process firmware.
pub const INPROC_BUILD: &str = concat!("plantlab-fw-inproc ", env!("CARGO_PKG_VERSION"));

#[cfg(feature = "in-process")]
impl Default for InProcess {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(feature = "in-process")]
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

#[cfg(feature = "in-process")]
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
        let io = |error| LinkError::Io {
            what: format!("cannot connect to {addr}"),
            error,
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
        stream.set_nodelay(true).map_err(|error| LinkError::Io {
            what: "cannot set TCP_NODELAY".into(),
            error,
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
            .map_err(|error| LinkError::SerialOpen {
                port: path.to_string(),
                error,
            })?;
        Ok(Self {
            stream,
            peer: path.to_string(),
        })
    }
}

impl<S: TimedStream> Transport for StreamTransport<S> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.stream.write_all(bytes).map_err(|error| LinkError::Io {
            what: format!("send to {}", self.peer),
            error,
        })
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> Result<usize, LinkError> {
        let closed = || LinkError::Io {
            what: format!("receive from {}", self.peer),
            error: ErrorKind::UnexpectedEof.into(),
        };
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(0);
            }
            let _ = self.stream.set_read_wait(left);
            match self.stream.read(buf) {
                Ok(0) if S::ZERO_READ_IS_EOF => return Err(closed()),
                // A serial read that returns nothing before the deadline (or is interrupted)
                // does not end the wait.
                Ok(0) => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Ok(n) => return Ok(n),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Ok(0)
                }
                Err(error) => {
                    return Err(LinkError::Io {
                        what: format!("receive from {}", self.peer),
                        error,
                    })
                }
            }
        }
    }

    fn describe(&self) -> String {
        format!("{} {}", S::KIND, self.peer)
    }
}

/// Per-frame probabilities of injected faults.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FaultRates {
    /// The frame is lost.
    pub drop: f64,
    /// One byte of the frame is changed (never into a delimiter).
    pub corrupt: f64,
    /// The frame arrives twice.
    pub duplicate: f64,
    /// The frame arrives after the next one.
    pub delay: f64,
}

/// Faults injected in one direction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultCounts {
    /// Frames dropped.
    pub dropped: u64,
    /// Frames corrupted.
    pub corrupted: u64,
    /// Frames duplicated.
    pub duplicated: u64,
    /// Frames delayed behind the next one.
    pub delayed: u64,
}

impl std::fmt::Display for FaultCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} dropped, {} corrupted, {} duplicated, {} delayed",
            self.dropped, self.corrupted, self.duplicated, self.delayed
        )
    }
}

/// What the fault injector did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FaultLog {
    /// On frames sent to the firmware.
    pub to_firmware: FaultCounts,
    /// On frames received from the firmware.
    pub from_firmware: FaultCounts,
    /// Lockstep `seq` of every Sensor or Actuate frame hit by a fault.
    pub seqs: std::collections::BTreeSet<u32>,
}

/// Test faults: drops, corrupts, duplicates and delays frames at seeded rates, on the frames
/// sent to the firmware (`rate` is their corruption) and on those received from it, to
/// exercise every bad-frame path of both sides.
pub struct Corrupting<T> {
    inner: T,
    /// Probability that a sent frame is corrupted.
    pub rate: f64,
    /// Probabilities of a sent frame being dropped, duplicated, delayed (`corrupt` unused:
    /// that is `rate`).
    pub sent: FaultRates,
    /// Fault probabilities of received frames.
    pub received: FaultRates,
    /// One stream per direction (sent, received): a frame's fault depends on its place in its
    /// own direction only, not on how sends and receives interleave in wall time.
    rng: [rand_chacha::ChaCha8Rng; 2],
    /// Sent frames corrupted so far.
    pub corrupted: u64,
    /// Frames sent before faults start (the handshake and configuration pass clean).
    pub quiet_sends: u64,
    sends: u64,
    log: std::sync::Arc<std::sync::Mutex<FaultLog>>,
    held_sent: Option<Vec<u8>>,
    held_received: Option<Vec<u8>>,
    rx_partial: Vec<u8>,
    rx_ready: std::collections::VecDeque<u8>,
}

/// One fault drawn for a frame.
enum Fault {
    None,
    Drop,
    Corrupt,
    Duplicate,
    Delay,
}

/// Offset of the received frames' fault stream from the sent frames' seed.
const RECEIVED_STREAM: u64 = 0x9e37_79b9_7f4a_7c15;

/// Change one byte of `frame` (its delimiter excluded) without creating a delimiter; which
/// byte and how come from `detail`, one draw whatever the frame's length (so that the stream's
/// later draws do not depend on it: an Actuate's length varies with its measured step cost).
fn corrupt_frame(frame: &mut [u8], detail: u64) {
    let body = frame.len() - 1;
    // The high 32 bits pick the byte (a multiply-shift, uniform enough for a test fault) …
    let i = (((detail >> 32) * body as u64) >> 32) as usize;
    // … the low ones the flip, 1..=255.
    let flip = (1 + (detail & 0xffff_ffff) % 255) as u8;
    let byte = frame[i];
    let flipped = byte ^ flip;
    // Never create a delimiter: the frame stays one frame, with a bad byte.
    frame[i] = match flipped {
        0 if byte != 0xff => !byte,
        0 => 0x55,
        _ => flipped,
    };
}

/// `seq` of a whole encoded Sensor or Actuate frame.
fn frame_seq(frame: &[u8]) -> Option<u32> {
    let mut decoder = plantlab_shared::FrameDecoder::new();
    let mut seq = None;
    decoder.feed(frame, |f| {
        seq = match f {
            Ok(plantlab_shared::Frame::Sensor(s)) => Some(s.seq),
            Ok(plantlab_shared::Frame::Actuate(a)) => Some(a.seq),
            _ => None,
        }
    });
    seq
}

impl<T: Transport> Corrupting<T> {
    /// Corrupt each sent frame with probability `rate`, drawn from stream `seed`.
    pub fn new(inner: T, rate: f64, seed: u64) -> Self {
        Self::with_faults(
            inner,
            FaultRates {
                corrupt: rate,
                ..FaultRates::default()
            },
            FaultRates::default(),
            seed,
        )
    }

    /// Inject `sent` faults on the frames sent and `received` on those received, drawn from
    /// stream `seed`.
    pub fn with_faults(inner: T, sent: FaultRates, received: FaultRates, seed: u64) -> Self {
        use rand::SeedableRng;
        Self {
            inner,
            rate: sent.corrupt,
            sent,
            received,
            rng: [
                rand_chacha::ChaCha8Rng::seed_from_u64(seed),
                rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ RECEIVED_STREAM),
            ],
            corrupted: 0,
            quiet_sends: 0,
            sends: 0,
            log: Default::default(),
            held_sent: None,
            held_received: None,
            rx_partial: Vec::new(),
            rx_ready: std::collections::VecDeque::new(),
        }
    }

    /// The transport the faults are injected on.
    pub fn inner(&self) -> &T {
        &self.inner
    }

    /// What was injected so far.
    pub fn log(&self) -> FaultLog {
        self.log_handle()
            .lock()
            .map(|l| l.clone())
            .unwrap_or_default()
    }

    /// The log, shared: it stays readable once the transport is boxed into a link.
    pub fn log_handle(&self) -> std::sync::Arc<std::sync::Mutex<FaultLog>> {
        self.log.clone()
    }

    /// The fault stream of the frames sent (`sending`) or received.
    fn stream(&mut self, sending: bool) -> &mut rand_chacha::ChaCha8Rng {
        &mut self.rng[usize::from(!sending)]
    }

    /// Draw the fault of one frame (at most one kind per frame) from the stream of its
    /// direction, with the detail of a corruption: two draws a frame, whatever the fault.
    fn draw(&mut self, rates: FaultRates, sending: bool) -> (Fault, u64) {
        use rand::Rng;
        let stream = self.stream(sending);
        let x: f64 = stream.gen();
        let detail: u64 = stream.gen();
        let mut edge = 0.0;
        for (p, fault) in [
            (rates.drop, Fault::Drop),
            (rates.corrupt, Fault::Corrupt),
            (rates.duplicate, Fault::Duplicate),
            (rates.delay, Fault::Delay),
        ] {
            edge += p.clamp(0.0, 1.0);
            if x < edge {
                return (fault, detail);
            }
        }
        (Fault::None, detail)
    }

    /// Draw and apply a fault to `frame`, pushing the frames to deliver now onto `out`;
    /// true when the frame is held back to go after the next one.
    fn inject(
        &mut self,
        frame: &[u8],
        rates: FaultRates,
        sending: bool,
        out: &mut Vec<Vec<u8>>,
    ) -> bool {
        let (fault, detail) = if frame.len() > 1 && self.sends > self.quiet_sends {
            self.draw(rates, sending)
        } else {
            (Fault::None, 0)
        };
        let log = self.log.clone();
        let Ok(mut log) = log.lock() else {
            out.push(frame.to_vec());
            return false;
        };
        if !matches!(fault, Fault::None) {
            if let Some(seq) = frame_seq(frame) {
                log.seqs.insert(seq);
            }
        }
        let counts = if sending {
            &mut log.to_firmware
        } else {
            &mut log.from_firmware
        };
        match fault {
            Fault::None => out.push(frame.to_vec()),
            Fault::Drop => counts.dropped += 1,
            Fault::Corrupt => {
                let mut copy = frame.to_vec();
                corrupt_frame(&mut copy, detail);
                counts.corrupted += 1;
                if sending {
                    self.corrupted += 1;
                }
                out.push(copy);
            }
            Fault::Duplicate => {
                counts.duplicated += 1;
                out.push(frame.to_vec());
                out.push(frame.to_vec());
            }
            Fault::Delay => {
                counts.delayed += 1;
                return true;
            }
        }
        false
    }
}

impl<T: Transport> Transport for Corrupting<T> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        let rates = FaultRates {
            corrupt: self.rate,
            ..self.sent
        };
        let mut out = Vec::new();
        self.sends += 1;
        let held = self.inject(bytes, rates, true, &mut out);
        if let Some(late) = self.held_sent.take() {
            out.push(late);
        }
        if held {
            self.held_sent = Some(bytes.to_vec());
        }
        for frame in out {
            self.inner.send(&frame)?;
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> Result<usize, LinkError> {
        let mut chunk = [0u8; 512];
        while self.rx_ready.is_empty() {
            let n = self.inner.recv(&mut chunk, deadline)?;
            if n == 0 {
                return Ok(0);
            }
            for &b in &chunk[..n] {
                self.rx_partial.push(b);
                if b != 0 {
                    continue;
                }
                let frame = std::mem::take(&mut self.rx_partial);
                let mut out = Vec::new();
                let held = self.inject(&frame, self.received, false, &mut out);
                if let Some(late) = self.held_received.take() {
                    out.push(late);
                }
                if held {
                    self.held_received = Some(frame);
                }
                self.rx_ready.extend(out.into_iter().flatten());
            }
        }
        let n = self.rx_ready.len().min(buf.len());
        for (slot, b) in buf.iter_mut().zip(self.rx_ready.drain(..n)) {
            *slot = b;
        }
        Ok(n)
    }

    fn describe(&self) -> String {
        let pct = |r: &FaultRates, corrupt: f64| {
            format!(
                "drop {:.1} %, corrupt {:.1} %, duplicate {:.1} %, delay {:.1} %",
                r.drop * 100.0,
                corrupt * 100.0,
                r.duplicate * 100.0,
                r.delay * 100.0
            )
        };
        format!(
            "{} (faults to firmware: {}; from firmware: {})",
            self.inner.describe(),
            pct(&self.sent, self.rate),
            pct(&self.received, self.received.corrupt)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The operating-system error is in the message once, and not chained again as a source
    /// (which `{e:#}` would print a second time).
    #[test]
    fn a_link_error_states_its_cause_once() {
        let refused = TcpTransport::connect("127.0.0.1:1", Duration::from_millis(200));
        let Err(error) = refused else {
            panic!("port 1 accepted a connection");
        };
        assert!(std::error::Error::source(&error).is_none(), "{error:?}");
        let message = error.to_string();
        assert!(message.contains("127.0.0.1:1"), "{message}");
        assert_eq!(message.matches("os error").count(), 1, "{message}");
        let Err(error) = SerialTransport::open("/dev/no-such-port", 115_200) else {
            panic!("a missing device opened");
        };
        assert!(std::error::Error::source(&error).is_none(), "{error:?}");
        assert!(error.to_string().contains("/dev/no-such-port"), "{error}");
    }

    use crate::link::Link;
    use plantlab_shared::frame::LinkCounters;
    use plantlab_shared::{Actuate, ActuateFlags, Channels, Frame, Hello, Status};
    use std::collections::VecDeque;

    /// One answer of a [`Script`]ed read.
    enum Step {
        /// These bytes (as many as the buffer takes; the rest stay for the next read).
        Bytes(Vec<u8>),
        /// Nothing within the wait.
        Timeout,
        /// A read of 0 bytes.
        Zero,
        /// An I/O error of this kind.
        Fail(ErrorKind),
    }

    /// A stream whose reads follow a script (then time out), recording every wait it was given
    /// and every byte written to it, `chunk` bytes at most per write.
    struct Script {
        steps: VecDeque<Step>,
        waits: Vec<Duration>,
        written: Vec<u8>,
        chunk: usize,
    }

    impl Script {
        fn new(steps: Vec<Step>) -> Self {
            Self {
                steps: steps.into(),
                waits: Vec::new(),
                written: Vec::new(),
                chunk: usize::MAX,
            }
        }

        /// A transport over this script, serial-like (`tcp`: a zero read is the end).
        fn transport(self) -> StreamTransport<Self> {
            StreamTransport {
                stream: self,
                peer: "script".into(),
            }
        }
    }

    impl Read for Script {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            match self.steps.pop_front() {
                Some(Step::Bytes(mut bytes)) => {
                    let n = bytes.len().min(buf.len());
                    buf[..n].copy_from_slice(&bytes[..n]);
                    if n < bytes.len() {
                        self.steps.push_front(Step::Bytes(bytes.split_off(n)));
                    }
                    Ok(n)
                }
                Some(Step::Zero) => Ok(0),
                Some(Step::Fail(kind)) => Err(kind.into()),
                Some(Step::Timeout) | None => Err(ErrorKind::TimedOut.into()),
            }
        }
    }

    impl Write for Script {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let n = buf.len().min(self.chunk);
            self.written.extend_from_slice(&buf[..n]);
            Ok(n)
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl TimedStream for Script {
        const KIND: &'static str = "serial";
        const ZERO_READ_IS_EOF: bool = false;

        fn set_read_wait(&mut self, wait: Duration) -> std::io::Result<()> {
            self.waits.push(wait);
            Ok(())
        }
    }

    /// A [`Script`] with TCP's meaning of a zero read.
    struct TcpScript(Script);

    impl Read for TcpScript {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            self.0.read(buf)
        }
    }

    impl Write for TcpScript {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.write(buf)
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl TimedStream for TcpScript {
        const KIND: &'static str = "tcp";
        const ZERO_READ_IS_EOF: bool = true;

        fn set_read_wait(&mut self, wait: Duration) -> std::io::Result<()> {
            self.0.set_read_wait(wait)
        }
    }

    /// Frames the firmware sends, and their bytes back to back.
    fn firmware_frames() -> (Vec<Frame>, Vec<u8>) {
        let mut u = Channels::new();
        u.extend([-70_000, 0, 65_535]);
        let frames = vec![
            Frame::Hello(Hello::new("plantlab-fw-script", 3, 25_000_000)),
            Frame::Actuate(Actuate {
                seq: 1_000_000,
                u,
                cost: 4_321,
                flags: ActuateFlags(ActuateFlags::SATURATED),
            }),
            Frame::Status(Status {
                configured: true,
                failsafe: false,
                counters: LinkCounters {
                    frames_ok: 9,
                    ..LinkCounters::default()
                },
            }),
        ];
        let mut bytes = Vec::new();
        for f in &frames {
            let mut buf = [0u8; plantlab_shared::MAX_FRAME_LEN];
            let n = f.encode(&mut buf).unwrap();
            bytes.extend_from_slice(&buf[..n]);
        }
        (frames, bytes)
    }

    /// Every good frame a link over `script` receives until a read times out.
    fn receive_all(script: Script) -> (Vec<Frame>, Link<StreamTransport<Script>>) {
        let mut link = Link::new(script.transport());
        let mut got = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(60);
        while let Some(frame) = link.recv(deadline).unwrap() {
            got.push(frame);
        }
        (got, link)
    }

    fn far() -> Instant {
        Instant::now() + Duration::from_secs(60)
    }

    #[test]
    fn frames_split_across_reads_at_every_position_are_reassembled() {
        let (frames, bytes) = firmware_frames();
        for cut in 0..=bytes.len() {
            let script = Script::new(vec![
                Step::Bytes(bytes[..cut].to_vec()),
                Step::Bytes(bytes[cut..].to_vec()),
            ]);
            let (got, link) = receive_all(script);
            assert_eq!(got, frames, "cut at byte {cut}");
            assert_eq!(link.counters.bad_frames(), 0, "cut at byte {cut}");
            assert_eq!(link.bytes.1, bytes.len() as u64);
        }
        // Two cuts: every pair of positions, a timeout between the pieces as well.
        for a in 0..=bytes.len() {
            for b in a..=bytes.len() {
                let script = Script::new(vec![
                    Step::Bytes(bytes[..a].to_vec()),
                    Step::Bytes(bytes[a..b].to_vec()),
                    Step::Bytes(bytes[b..].to_vec()),
                ]);
                assert_eq!(receive_all(script).0, frames, "cuts at {a} and {b}");
            }
        }
        // One byte per read.
        let script = Script::new(bytes.iter().map(|&b| Step::Bytes(vec![b])).collect());
        let (got, link) = receive_all(script);
        assert_eq!(got, frames);
        assert_eq!(link.counters.frames_ok, 3);
    }

    #[test]
    fn a_partial_frame_then_a_timeout_is_completed_by_the_next_read() {
        let (frames, bytes) = firmware_frames();
        for cut in 1..bytes.len() {
            let script = Script::new(vec![
                Step::Bytes(bytes[..cut].to_vec()),
                Step::Timeout,
                Step::Bytes(bytes[cut..].to_vec()),
            ]);
            let mut link = Link::new(script.transport());
            let mut before = Vec::new();
            while let Some(frame) = link.recv(far()).unwrap() {
                before.push(frame);
            }
            // Only the frames whole before the cut; the timeout is `None`, not an error.
            let whole = bytes[..cut].iter().filter(|&&b| b == 0).count();
            assert_eq!(before, frames[..whole], "cut at {cut}");
            let mut after = Vec::new();
            while let Some(frame) = link.recv(far()).unwrap() {
                after.push(frame);
            }
            assert_eq!(after, frames[whole..], "cut at {cut}");
            assert_eq!(link.counters.bad_frames(), 0);
        }
    }

    #[test]
    fn garbage_between_frames_is_one_bad_frame_and_the_next_frame_decodes() {
        let (frames, bytes) = firmware_frames();
        let hello_len = bytes.iter().position(|&b| b == 0).unwrap() + 1;
        let (first, rest) = bytes.split_at(hello_len);
        // Garbage ending in a delimiter: one bad frame, nothing else lost.
        let long: Vec<u8> = [7; 400].into_iter().chain([0]).collect();
        for garbage in [&[0x55u8, 0x01, 0x02, 0][..], &long, &[0xff, 0xfe, 0x00]] {
            let mut stream = first.to_vec();
            stream.extend_from_slice(garbage);
            stream.extend_from_slice(rest);
            let (got, link) = receive_all(Script::new(vec![Step::Bytes(stream)]));
            assert_eq!(got, frames, "garbage {garbage:?}");
            assert_eq!(link.counters.bad_frames(), 1, "{:?}", link.counters);
        }
        // Garbage without a delimiter runs into the next frame: that frame is the bad one
        // (short garbage as a bad frame, long garbage as an oversize one).
        for garbage in [&[0x42u8, 0x17][..], &[7; 400]] {
            let mut stream = first.to_vec();
            stream.extend_from_slice(garbage);
            stream.extend_from_slice(rest);
            let (got, link) = receive_all(Script::new(vec![Step::Bytes(stream)]));
            assert_eq!(got, [frames[0].clone(), frames[2].clone()]);
            assert_eq!(link.counters.bad_frames(), 1, "{:?}", link.counters);
        }
        // Runs of delimiters are idle line, not frames.
        let mut stream = vec![0, 0, 0];
        stream.extend_from_slice(&bytes);
        let (got, link) = receive_all(Script::new(vec![Step::Bytes(stream)]));
        assert_eq!(got, frames);
        assert_eq!(link.counters.bad_frames(), 0);
    }

    #[test]
    fn recv_waits_at_most_until_the_deadline() {
        let mut t = Script::new(vec![Step::Bytes(vec![1, 2, 3])]).transport();
        let mut buf = [0u8; 8];
        // A passed deadline reads nothing and leaves the bytes for later.
        assert_eq!(t.recv(&mut buf, Instant::now()).unwrap(), 0);
        assert!(t.stream.waits.is_empty());
        let start = Instant::now();
        let deadline = start + Duration::from_millis(250);
        assert_eq!(t.recv(&mut buf, deadline).unwrap(), 3);
        assert_eq!(&buf[..3], [1, 2, 3]);
        let wait = t.stream.waits[0];
        assert!(
            wait > Duration::ZERO && wait <= Duration::from_millis(250),
            "{wait:?}"
        );
        // A read that times out or would block is "nothing yet".
        assert_eq!(t.recv(&mut buf, deadline).unwrap(), 0);
        t.stream.steps.push_back(Step::Fail(ErrorKind::WouldBlock));
        assert_eq!(t.recv(&mut buf, deadline).unwrap(), 0);
        // A small buffer takes what fits; the rest comes next.
        t.stream.steps.push_back(Step::Bytes(vec![4, 5, 6]));
        assert_eq!(t.recv(&mut buf[..2], deadline).unwrap(), 2);
        assert_eq!(t.recv(&mut buf, deadline).unwrap(), 1);
        assert_eq!(buf[0], 6);
    }

    #[test]
    fn a_zero_read_ends_a_tcp_stream_but_not_a_serial_port() {
        // A serial port's empty or interrupted read waits on for the bytes after it.
        let mut serial = Script::new(vec![
            Step::Zero,
            Step::Fail(ErrorKind::Interrupted),
            Step::Bytes(vec![9]),
        ])
        .transport();
        let mut buf = [0u8; 4];
        assert_eq!(serial.recv(&mut buf, far()).unwrap(), 1);
        assert_eq!(buf[0], 9);
        // … and returns nothing only when the wait is over.
        serial.stream.steps.push_back(Step::Zero);
        assert_eq!(serial.recv(&mut buf, far()).unwrap(), 0);
        assert!(serial.stream.steps.is_empty());
        let mut tcp = StreamTransport {
            stream: TcpScript(Script::new(vec![Step::Zero])),
            peer: "127.0.0.1:9".into(),
        };
        let Err(LinkError::Io { what, error }) = tcp.recv(&mut buf, far()) else {
            panic!("a closed TCP stream read as data");
        };
        assert_eq!(error.kind(), ErrorKind::UnexpectedEof);
        assert!(what.contains("127.0.0.1:9"), "{what}");
        assert_eq!(tcp.describe(), "tcp 127.0.0.1:9");
        // Any other error is the transport's failure, with the peer named.
        let mut broken = Script::new(vec![Step::Fail(ErrorKind::BrokenPipe)]).transport();
        let Err(LinkError::Io { what, error }) = broken.recv(&mut buf, far()) else {
            panic!("a broken port read as data");
        };
        assert_eq!(error.kind(), ErrorKind::BrokenPipe);
        assert_eq!(what, "receive from script");
        assert_eq!(broken.describe(), "serial script");
    }

    #[test]
    fn send_writes_every_byte_through_short_writes() {
        let (_, bytes) = firmware_frames();
        let mut script = Script::new(Vec::new());
        script.chunk = 3;
        let mut t = script.transport();
        t.send(&bytes).unwrap();
        assert_eq!(t.stream.written, bytes);
        // A stream that takes nothing fails the send, naming the peer.
        t.stream.chunk = 0;
        let Err(LinkError::Io { what, error }) = t.send(&bytes) else {
            panic!("a stuck write succeeded");
        };
        assert_eq!(error.kind(), ErrorKind::WriteZero);
        assert_eq!(what, "send to script");
    }
}
