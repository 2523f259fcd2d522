//! The firmware application: handshake, configuration, lockstep control and failsafe, over any
//! byte transport.
//!
//! [`App`] is a state machine fed with received bytes and the current time; it writes its answers
//! to an [`embedded_io::Write`]. [`run`] is the endless loop of an MCU binary over an
//! `embedded_io` serial port; the host links the same `App` in-process.
//!
//! - Hello (from the host) → answer with this build's Hello, drop the configuration; an
//!   incompatible Hello is answered with Hello plus an Error naming the version mismatch.
//! - Configure → build the law; answer Status, or Error naming the bad field (then failsafe).
//! - Sensor → exactly one Actuate with the same `seq`, the step's cost and flags.
//! - Status (from the host) → this firmware's Status (state and link counters).
//! - Failsafe (safe outputs, flagged in every Actuate, announced by a Status frame) on: a bad
//!   configuration; [`LinkConfig::timeout_ms`] without a good frame; more than
//!   [`LinkConfig::max_consecutive_bad_frames`] bad frames in a row. The next good Sensor ends a
//!   link failsafe and restarts the law from its initial state (the plant sat at the safe output
//!   meanwhile); a configuration failsafe lasts until a good Configure.

use crate::controller::{Controller, Law, CAPABILITIES};
use plantlab_shared::frame::LinkCounters;
use plantlab_shared::{
    encode_frame, Actuate, ActuateFlags, Channels, DecodeError, ErrorCode, ErrorReport, Frame,
    FrameBody, FrameDecoder, Hello, LinkConfig, Sensor, Status, MAX_FRAME_LEN,
};

/// A counter of the target's cycles, for the cost of a control step.
pub trait CycleCounter {
    /// Current count (any origin; may wrap).
    fn now(&mut self) -> u32;
    /// Cycles since `start` (a value `now` returned), handling wrap-around.
    fn since(&mut self, start: u32) -> u32;
    /// Counter clock in Hz; 0 when the count is in nanoseconds.
    fn clock_hz(&self) -> u32;
}

/// Why outputs are held safe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Failsafe {
    /// Normal operation.
    Off,
    /// No good frame within the link timeout.
    Timeout,
    /// Too many consecutive bad frames.
    BadFrames,
    /// The last Configure was refused.
    BadConfiguration,
}

/// The firmware application state machine.
pub struct App<K: CycleCounter> {
    decoder: FrameDecoder,
    law: Law,
    configured: bool,
    link: LinkConfig,
    counters: LinkCounters,
    failsafe: Failsafe,
    consecutive_bad: u16,
    last_good_ms: u32,
    counter: K,
    build: &'static str,
}

impl<K: CycleCounter> App<K> {
    /// A new, unconfigured application named `build` (sent in Hello).
    pub fn new(build: &'static str, counter: K) -> Self {
        Self {
            decoder: FrameDecoder::new(),
            law: Law::Off,
            configured: false,
            link: LinkConfig::default(),
            counters: LinkCounters::default(),
            failsafe: Failsafe::Off,
            consecutive_bad: 0,
            last_good_ms: 0,
            counter,
            build,
        }
    }

    /// This build's Hello.
    pub fn hello(&self) -> Hello {
        Hello::new(self.build, CAPABILITIES, self.counter.clock_hz())
    }

    /// Firmware state and counters.
    pub fn status(&self) -> Status {
        Status {
            configured: self.configured,
            failsafe: self.failsafe != Failsafe::Off,
            counters: self.counters,
        }
    }

    /// Announce this build (at start-up).
    pub fn start<W: embedded_io::Write>(
        &mut self,
        now_ms: u32,
        out: &mut W,
    ) -> Result<(), W::Error> {
        self.last_good_ms = now_ms;
        send(out, &self.hello())
    }

    /// Take received bytes at time `now_ms`, writing every answer to `out`.
    pub fn on_bytes<W: embedded_io::Write>(
        &mut self,
        bytes: &[u8],
        now_ms: u32,
        out: &mut W,
    ) -> Result<(), W::Error> {
        let mut rest = bytes;
        while let Some(result) = self.decoder.take(&mut rest) {
            self.on_frame(result, now_ms, out)?;
        }
        Ok(())
    }

    /// Check the link timeout at time `now_ms`; call whenever no bytes are pending.
    pub fn poll<W: embedded_io::Write>(
        &mut self,
        now_ms: u32,
        out: &mut W,
    ) -> Result<(), W::Error> {
        let silent = now_ms.wrapping_sub(self.last_good_ms) > self.link.timeout_ms;
        if self.configured && self.failsafe == Failsafe::Off && silent {
            self.counters.timeouts = self.counters.timeouts.saturating_add(1);
            self.enter_failsafe(Failsafe::Timeout, out)?;
        }
        Ok(())
    }

    fn on_frame<W: embedded_io::Write>(
        &mut self,
        result: Result<Frame, DecodeError>,
        now_ms: u32,
        out: &mut W,
    ) -> Result<(), W::Error> {
        let frame = match result {
            Ok(frame) => frame,
            Err(e) => {
                e.count(&mut self.counters);
                self.consecutive_bad = self.consecutive_bad.saturating_add(1);
                if self.consecutive_bad > self.link.max_consecutive_bad_frames
                    && self.failsafe == Failsafe::Off
                    && self.configured
                {
                    self.enter_failsafe(Failsafe::BadFrames, out)?;
                }
                return Ok(());
            }
        };
        self.counters.frames_ok = self.counters.frames_ok.saturating_add(1);
        self.consecutive_bad = 0;
        self.last_good_ms = now_ms;
        match frame {
            Frame::Hello(peer) => {
                self.law = Law::Off;
                self.configured = false;
                self.failsafe = Failsafe::Off;
                send(out, &self.hello())?;
                if !peer.is_compatible() {
                    let report = ErrorReport::new(
                        ErrorCode::VersionMismatch,
                        "protocol_version",
                        peer.protocol_version as f32,
                    );
                    send(out, &report)?;
                }
                Ok(())
            }
            Frame::Configure(c) => match Law::from_config(&c.controller) {
                Ok(law) => {
                    self.law = law;
                    self.link = c.link;
                    self.configured = true;
                    self.failsafe = Failsafe::Off;
                    send(out, &self.status())
                }
                Err(report) => {
                    self.law = Law::Off;
                    self.configured = false;
                    self.failsafe = Failsafe::BadConfiguration;
                    self.counters.failsafe_entries =
                        self.counters.failsafe_entries.saturating_add(1);
                    send(out, &report)
                }
            },
            Frame::Sensor(s) => self.on_sensor(&s, out),
            // A Status from the host asks for ours.
            Frame::Status(_) => send(out, &self.status()),
            // Frames only the firmware sends: counted as received, otherwise ignored.
            Frame::Actuate(_) | Frame::Error(_) => Ok(()),
        }
    }

    fn on_sensor<W: embedded_io::Write>(
        &mut self,
        s: &Sensor,
        out: &mut W,
    ) -> Result<(), W::Error> {
        if matches!(self.failsafe, Failsafe::Timeout | Failsafe::BadFrames) {
            self.failsafe = Failsafe::Off;
            self.law.reset();
        }
        let mut u = Channels::new();
        let mut flags = 0u8;
        let mut cost = 0;
        if !self.configured {
            flags |= ActuateFlags::NOT_CONFIGURED | ActuateFlags::FAILSAFE;
            self.law.safe_output(&mut u);
        } else {
            let start = self.counter.now();
            let step = self.law.step(&s.y, &s.r, &mut u);
            cost = self.counter.since(start);
            if step.saturated {
                flags |= ActuateFlags::SATURATED;
            }
            if step.bad_input {
                flags |= ActuateFlags::BAD_INPUT;
            }
            if self.failsafe != Failsafe::Off {
                flags |= ActuateFlags::FAILSAFE;
                self.law.safe_output(&mut u);
            }
        }
        let answer = Actuate {
            seq: s.seq,
            u,
            cost,
            flags: ActuateFlags(flags),
        };
        send(out, &answer)
    }

    fn enter_failsafe<W: embedded_io::Write>(
        &mut self,
        cause: Failsafe,
        out: &mut W,
    ) -> Result<(), W::Error> {
        self.failsafe = cause;
        self.counters.failsafe_entries = self.counters.failsafe_entries.saturating_add(1);
        send(out, &self.status())
    }
}

/// Encode and write one frame (only the kinds the firmware sends are encoded, so only their
/// encoders take flash). Every frame this firmware builds fits [`MAX_FRAME_LEN`]; one that did
/// not would be dropped rather than sent truncated.
fn send<W: embedded_io::Write, B: FrameBody>(out: &mut W, body: &B) -> Result<(), W::Error> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    match encode_frame(body, &mut buf) {
        Ok(n) => out.write_all(buf.get(..n).unwrap_or(&[])),
        Err(_) => Ok(()),
    }
}

/// A monotonic millisecond clock of the target.
pub trait MillisClock {
    /// Milliseconds since start (wrapping).
    fn now_ms(&mut self) -> u32;
}

/// The MCU main loop: announce, then forever feed received bytes to `app` and check the link
/// timeout. Returns only on a serial error.
pub fn run<S, K, C>(app: &mut App<K>, serial: &mut S, clock: &mut C) -> S::Error
where
    S: embedded_io::Read + embedded_io::ReadReady + embedded_io::Write,
    K: CycleCounter,
    C: MillisClock,
{
    if let Err(e) = app.start(clock.now_ms(), serial) {
        return e;
    }
    let mut buf = [0u8; 32];
    loop {
        let step = match serial.read_ready() {
            Ok(true) => match serial.read(&mut buf) {
                Ok(n) => app.on_bytes(buf.get(..n).unwrap_or(&[]), clock.now_ms(), serial),
                Err(e) => Err(e),
            },
            Ok(false) => app.poll(clock.now_ms(), serial),
            Err(e) => Err(e),
        };
        if let Err(e) = step {
            return e;
        }
    }
}
