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
            error: std::io::Error::other(e),
        })?;
        self.sent += 1;
        self.bytes.0 += n as u64;
        self.transport.send(&self.tx[..n])
    }

    /// The next good frame received before `deadline`; bad frames are counted and skipped.
    pub fn recv(&mut self, deadline: Instant) -> Result<Option<Frame>, LinkError> {
        loop {
            let pending = &self.rx[self.rx_pos..self.rx_len];
            let mut rest = pending;
            let result = self.decoder.take(&mut rest);
            self.rx_pos = self.rx_len - rest.len();
            match result {
                Some(Ok(frame)) => {
                    self.counters.frames_ok += 1;
                    return Ok(Some(frame));
                }
                Some(Err(e)) => {
                    e.count(&mut self.counters);
                    continue;
                }
                None => {}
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

    /// Send `request`, then hand each received frame to `pick` until it takes one; the frames
    /// it declines are passed over. `Ok(None)` when `timeout` passes first.
    pub fn exchange<R>(
        &mut self,
        request: &Frame,
        timeout: Duration,
        mut pick: impl FnMut(Frame) -> Option<R>,
    ) -> Result<Option<R>, LinkError> {
        self.send(request)?;
        let deadline = Instant::now() + timeout;
        while let Some(frame) = self.recv(deadline)? {
            if let Some(taken) = pick(frame) {
                return Ok(Some(taken));
            }
        }
        Ok(None)
    }

    fn timeout(&self, what: &'static str, waited: Duration) -> LinkError {
        LinkError::Timeout {
            what,
            waited,
            transport: self.describe(),
        }
    }

    /// Send the host's Hello and wait for the firmware's; refuse an incompatible firmware with
    /// an error naming both versions.
    pub fn handshake(&mut self, timeout: Duration) -> Result<Hello, LinkError> {
        let hello = Frame::Hello(Hello::new(HOST_BUILD, 0, 0));
        let h = self
            .exchange(&hello, timeout, |f| match f {
                Frame::Hello(h) => Some(h),
                _ => None,
            })?
            .ok_or_else(|| self.timeout("Hello", timeout))?;
        if !h.is_compatible() {
            return Err(LinkError::VersionMismatch {
                build: h.build.to_string(),
                firmware_version: h.protocol_version,
                firmware_schema: h.schema_hash,
                host_version: PROTOCOL_VERSION,
                host_schema: SCHEMA_HASH,
            });
        }
        Ok(h)
    }

    /// Send a Configure and wait for the firmware to accept it (Status) or refuse it (Error).
    pub fn configure(&mut self, cfg: &Configure, timeout: Duration) -> Result<Status, LinkError> {
        let answer = self.exchange(&Frame::Configure(cfg.clone()), timeout, |f| match f {
            Frame::Status(s) if s.configured => Some(Ok(s)),
            Frame::Error(e) => Some(Err(LinkError::Configuration {
                code: e.code,
                field: e.field.to_string(),
                value: e.value,
            })),
            _ => None,
        })?;
        answer.unwrap_or_else(|| Err(self.timeout("answer to Configure", timeout)))
    }

    /// The frame that asks the firmware for its Status (a Status carrying the host's counters).
    pub fn status_request(&self) -> Frame {
        Frame::Status(Status {
            configured: true,
            failsafe: false,
            counters: self.counters,
        })
    }

    /// Ask the firmware for its Status; `Ok(None)` when none arrives within `timeout`.
    pub fn request_status(&mut self, timeout: Duration) -> Result<Option<Status>, LinkError> {
        let request = self.status_request();
        self.exchange(&request, timeout, |f| match f {
            Frame::Status(s) => Some(s),
            _ => None,
        })
    }
}
