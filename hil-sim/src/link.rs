//! Frames over a [`Transport`]: encoding, streaming decoding with counted errors, the Hello
//! handshake and configuration.

use crate::transport::{LinkError, Transport};
use plantlab_shared::frame::LinkCounters;
use plantlab_shared::{
    Configure, Frame, FrameDecoder, Hello, Status, MAX_FRAME_LEN, PROTOCOL_VERSION, SCHEMA_HASH,
};
use std::time::{Duration, Instant};

/// Build name the host announces in its Hello.
pub const HOST_BUILD: &str = concat!("plantlab-host ", env!("CARGO_PKG_VERSION"));

/// A framed link to the firmware.
pub struct Link<T> {
    transport: T,
    decoder: FrameDecoder,
    rx: [u8; 512],
    rx_pos: usize,
    rx_len: usize,
    tx: [u8; MAX_FRAME_LEN],
    /// Bad frames received by the host, by kind.
    pub counters: LinkCounters,
    /// Frames sent.
    pub sent: u64,
    /// Bytes sent and received.
    pub bytes: (u64, u64),
    /// The firmware's Hello, after [`Link::handshake`].
    pub peer: Option<Hello>,
}

impl<T: Transport> Link<T> {
    /// A link over `transport`.
    pub fn new(transport: T) -> Self {
        Self {
            transport,
            decoder: FrameDecoder::new(),
            rx: [0; 512],
            rx_pos: 0,
            rx_len: 0,
            tx: [0; MAX_FRAME_LEN],
            counters: LinkCounters::default(),
            sent: 0,
            bytes: (0, 0),
            peer: None,
        }
    }

    /// The transport's name.
    pub fn describe(&self) -> String {
        self.transport.describe()
    }

    /// The transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// Encode and send one frame.
    pub fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        let n = frame.encode(&mut self.tx).map_err(|e| LinkError::Io {
            what: "encode frame".into(),
            source: std::io::Error::other(e),
        })?;
        self.sent += 1;
        self.bytes.0 += n as u64;
        self.transport.send(&self.tx[..n])
    }

    /// The next good frame received before `deadline`; bad frames are counted and skipped.
    pub fn recv(&mut self, deadline: Instant) -> Result<Option<Frame>, LinkError> {
        loop {
            while self.rx_pos < self.rx_len {
                let b = self.rx[self.rx_pos];
                self.rx_pos += 1;
                match self.decoder.push(b) {
                    Some(Ok(frame)) => {
                        self.counters.frames_ok += 1;
                        return Ok(Some(frame));
                    }
                    Some(Err(e)) => e.count(&mut self.counters),
                    None => {}
                }
            }
            let n = self.transport.recv(&mut self.rx, deadline)?;
            self.bytes.1 += n as u64;
            self.rx_pos = 0;
            self.rx_len = n;
            if n == 0 {
                return Ok(None);
            }
        }
    }

    /// Send the host's Hello and wait for the firmware's; refuse an incompatible firmware with
    /// an error naming both versions.
    pub fn handshake(&mut self, timeout: Duration) -> Result<Hello, LinkError> {
        self.send(&Frame::Hello(Hello::new(HOST_BUILD, 0, 0)))?;
        let deadline = Instant::now() + timeout;
        loop {
            match self.recv(deadline)? {
                Some(Frame::Hello(h)) => {
                    if !h.is_compatible() {
                        return Err(LinkError::VersionMismatch {
                            build: h.build.to_string(),
                            firmware_version: h.protocol_version,
                            firmware_schema: h.schema_hash,
                            host_version: PROTOCOL_VERSION,
                            host_schema: SCHEMA_HASH,
                        });
                    }
                    self.peer = Some(h.clone());
                    return Ok(h);
                }
                Some(_) => continue,
                None => {
                    return Err(LinkError::Timeout {
                        what: "Hello",
                        waited: timeout,
                        transport: self.describe(),
                    })
                }
            }
        }
    }

    /// Send a Configure and wait for the firmware to accept it (Status) or refuse it (Error).
    pub fn configure(&mut self, cfg: &Configure, timeout: Duration) -> Result<Status, LinkError> {
        self.send(&Frame::Configure(cfg.clone()))?;
        let deadline = Instant::now() + timeout;
        loop {
            match self.recv(deadline)? {
                Some(Frame::Status(s)) if s.configured => return Ok(s),
                Some(Frame::Error(e)) => {
                    return Err(LinkError::Configuration {
                        code: e.code,
                        field: e.field.to_string(),
                        value: e.value,
                    })
                }
                Some(_) => continue,
                None => {
                    return Err(LinkError::Timeout {
                        what: "answer to Configure",
                        waited: timeout,
                        transport: self.describe(),
                    })
                }
            }
        }
    }
}
