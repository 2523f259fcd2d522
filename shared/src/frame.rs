//! Frames of the plantlab lockstep protocol and their wire encoding.
//!
//! On the wire a frame is `COBS(tag | postcard(body) | crc16_le(tag | body)) 0x00`:
//! - `tag`: one explicit byte per frame kind (the `TAG_*` constants). Tags are never reused or
//!   renumbered; new kinds get new tags.
//! - `body`: the postcard encoding of the kind's struct (varint integers, zig-zag for signed).
//!   Enums inside bodies are encoded by postcard by declaration index: variants are only ever
//!   appended, never reordered (the golden-byte tests pin them).
//! - CRC-16/IBM-3740 (CCITT-FALSE: poly 0x1021, init 0xFFFF) over tag and body, little-endian.
//!
//! Sequence: the firmware (or the host, to ask for it) sends [`Hello`]; the host sends
//! [`Configure`]; the firmware answers [`Status`] (accepted) or [`ErrorReport`]; then, in lockstep,
//! the plant sends [`Sensor`] and the firmware answers exactly one [`Actuate`] with the same `seq`.
//!
//! Signals travel as raw integer counts (sensor LSBs, DAC LSBs) whose SI scale the configuration
//! gives, as on a real board: compact frames and a bit-exact fixed-point path.

use crate::params::{
    CascadeParams, FuzzyPidParams, InvalidParam, MlpParams, PidParams, PiezoStageParams,
    PrandtlIshlinskiiParams, SlidingModeParams, TaskSpaceParams,
};
use postcard::experimental::max_size::MaxSize;
use postcard_schema::Schema;
use serde::{Deserialize, Serialize};

/// Protocol version carried in [`Hello`]; bumped on any incompatible change.
pub const PROTOCOL_VERSION: u16 = 1;

/// Most signal channels a [`Sensor`] or [`Actuate`] frame carries.
pub const MAX_CHANNELS: usize = 4;

/// Largest un-stuffed payload, in bytes: the tag, the longest postcard body any frame kind can
/// have (postcard's `MaxSize`, derived from the types: a Configure carrying the 61 weights of the
/// MLP feedforward) and the CRC.
pub const MAX_PAYLOAD_LEN: usize = 1 + max_body_len() + 2;

/// Largest frame on the wire, in bytes: payload, COBS overhead and the `0x00` delimiter.
pub const MAX_FRAME_LEN: usize = MAX_PAYLOAD_LEN + MAX_PAYLOAD_LEN / 254 + 1 + 1;

// The decoder's buffer holds any frame a sender can build, stuffing and delimiter included.
const _: () = assert!(MAX_FRAME_LEN >= corncobs::max_encoded_len(MAX_PAYLOAD_LEN));

/// The longest postcard body of any frame kind, in bytes.
const fn max_body_len() -> usize {
    let sizes = [
        Hello::POSTCARD_MAX_SIZE,
        Configure::POSTCARD_MAX_SIZE,
        Sensor::POSTCARD_MAX_SIZE,
        Actuate::POSTCARD_MAX_SIZE,
        Status::POSTCARD_MAX_SIZE,
        ErrorReport::POSTCARD_MAX_SIZE,
    ];
    let mut longest = 0;
    let mut rest: &[usize] = &sizes;
    while let [size, tail @ ..] = rest {
        if *size > longest {
            longest = *size;
        }
        rest = tail;
    }
    longest
}

/// Hash of the wire layout of every frame kind, derived from the types: for each kind its tag,
/// the 64-bit FNV-1a hash of its postcard schema (field names, field types and order, enum
/// variant names and order; `postcard_schema`'s `Schema` derive) and its largest body (which
/// carries the capacities of its vectors and strings), folded with [`PROTOCOL_VERSION`] into a
/// 32-bit FNV-1a. Two sides built from different layouts refuse each other at Hello.
pub const SCHEMA_HASH: u32 = schema_hash();

/// See [`SCHEMA_HASH`].
const fn schema_hash() -> u32 {
    use postcard_schema::key::hash::fnv1a64::hash_ty_path;
    let kinds: [(u8, [u8; 8], usize); 6] = [
        (
            TAG_HELLO,
            hash_ty_path::<Hello>("Hello"),
            Hello::POSTCARD_MAX_SIZE,
        ),
        (
            TAG_CONFIGURE,
            hash_ty_path::<Configure>("Configure"),
            Configure::POSTCARD_MAX_SIZE,
        ),
        (
            TAG_SENSOR,
            hash_ty_path::<Sensor>("Sensor"),
            Sensor::POSTCARD_MAX_SIZE,
        ),
        (
            TAG_ACTUATE,
            hash_ty_path::<Actuate>("Actuate"),
            Actuate::POSTCARD_MAX_SIZE,
        ),
        (
            TAG_STATUS,
            hash_ty_path::<Status>("Status"),
            Status::POSTCARD_MAX_SIZE,
        ),
        (
            TAG_ERROR,
            hash_ty_path::<ErrorReport>("ErrorReport"),
            ErrorReport::POSTCARD_MAX_SIZE,
        ),
    ];
    let mut hash = fnv1a32_update(FNV1A32_BASIS, &PROTOCOL_VERSION.to_le_bytes());
    let mut rest: &[(u8, [u8; 8], usize)] = &kinds;
    while let [(tag, layout, max_len), tail @ ..] = rest {
        hash = fnv1a32_update(hash, &[*tag]);
        hash = fnv1a32_update(hash, layout);
        hash = fnv1a32_update(hash, &(*max_len as u32).to_le_bytes());
        rest = tail;
    }
    hash
}

/// Offset basis of the 32-bit FNV-1a hash.
const FNV1A32_BASIS: u32 = 0x811c_9dc5;

/// 32-bit FNV-1a, usable in constants.
pub const fn fnv1a32(bytes: &[u8]) -> u32 {
    fnv1a32_update(FNV1A32_BASIS, bytes)
}

/// Continue a 32-bit FNV-1a `hash` with `bytes`.
const fn fnv1a32_update(mut hash: u32, bytes: &[u8]) -> u32 {
    let mut rest = bytes;
    while let [byte, tail @ ..] = rest {
        hash ^= *byte as u32;
        hash = hash.wrapping_mul(0x0100_0193);
        rest = tail;
    }
    hash
}

/// Tag byte of [`Hello`].
pub const TAG_HELLO: u8 = 0x01;
/// Tag byte of [`Configure`].
pub const TAG_CONFIGURE: u8 = 0x02;
/// Tag byte of [`Sensor`].
pub const TAG_SENSOR: u8 = 0x03;
/// Tag byte of [`Actuate`].
pub const TAG_ACTUATE: u8 = 0x04;
/// Tag byte of [`Status`].
pub const TAG_STATUS: u8 = 0x05;
/// Tag byte of [`ErrorReport`].
pub const TAG_ERROR: u8 = 0x06;

/// The CRC used on every frame. On the host (`std`) it reads 16 bytes per table step (an 8 KiB
/// table); on the microcontroller one byte per step (512 bytes of flash). Both give the same
/// checksum.
#[cfg(feature = "std")]
pub(crate) const CRC16: crc::Crc<u16, crc::Table<16>> =
    crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_IBM_3740);
/// The CRC used on every frame (see the `std` build for the host's table).
#[cfg(not(feature = "std"))]
pub(crate) const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// Postcard output into a byte slice, written a byte at a time: a frame body is a few dozen
/// bytes of varints, and postcard's own slice output copies each varint with a call to
/// `memcpy`, which on the host costs more than the bytes. (The microcontroller keeps postcard's
/// slice output: the byte-wise writer takes 4.3 KB more flash there.)
#[cfg(feature = "std")]
struct BodyWriter<'a> {
    buf: &'a mut [u8],
    len: usize,
}

#[cfg(feature = "std")]
impl postcard::ser_flavors::Flavor for BodyWriter<'_> {
    type Output = usize;

    #[inline(always)]
    fn try_push(&mut self, byte: u8) -> postcard::Result<()> {
        let slot = self
            .buf
            .get_mut(self.len)
            .ok_or(postcard::Error::SerializeBufferFull)?;
        *slot = byte;
        self.len += 1;
        Ok(())
    }

    fn finalize(self) -> postcard::Result<usize> {
        Ok(self.len)
    }
}

/// Postcard-encode `value` into `buf`; returns the bytes written.
#[cfg(feature = "std")]
fn encode_body<T: Serialize>(value: &T, buf: &mut [u8]) -> postcard::Result<usize> {
    postcard::serialize_with_flavor(value, BodyWriter { buf, len: 0 })
}

/// Postcard-encode `value` into `buf`; returns the bytes written.
#[cfg(not(feature = "std"))]
fn encode_body<T: Serialize>(value: &T, buf: &mut [u8]) -> postcard::Result<usize> {
    postcard::to_slice(value, buf).map(|body| body.len())
}

/// Signal values of one frame, one per channel, as raw integer counts.
pub type Channels = heapless::Vec<i32, MAX_CHANNELS>;

/// Handshake: sent by the firmware at start and in answer to a host's Hello.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct Hello {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u16,
    /// [`SCHEMA_HASH`] of the sender.
    pub schema_hash: u32,
    /// Free-form build name of the sender (e.g. `plantlab-fw-qemu 0.1.0`).
    pub build: heapless::String<32>,
    /// Bit set of the control laws the sender runs (`1 << law index`, see [`ControllerConfig`]).
    pub capabilities: u32,
    /// Clock of the step-cost counter in Hz (cycles of this clock per [`Actuate::cost`]);
    /// 0 means `cost` is in nanoseconds of the host's clock.
    pub cost_clock_hz: u32,
}

impl Hello {
    /// A Hello of this build of the protocol with the given build name and capabilities.
    pub fn new(build: &str, capabilities: u32, cost_clock_hz: u32) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            schema_hash: SCHEMA_HASH,
            build: truncated(build),
            capabilities,
            cost_clock_hz,
        }
    }

    /// True when the peer speaks exactly this protocol (version and schema).
    pub fn is_compatible(&self) -> bool {
        self.protocol_version == PROTOCOL_VERSION && self.schema_hash == SCHEMA_HASH
    }
}

/// The longest prefix of `text` (whole characters) that fits `N` bytes.
fn truncated<const N: usize>(text: &str) -> heapless::String<N> {
    let mut out = heapless::String::new();
    for c in text.chars() {
        if out.push(c).is_err() {
            break;
        }
    }
    out
}

/// Link supervision settings of the firmware.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct LinkConfig {
    /// Silence after which the firmware enters failsafe, in milliseconds of its own clock.
    pub timeout_ms: u32,
    /// Consecutive bad frames after which the firmware enters failsafe.
    pub max_consecutive_bad_frames: u16,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            timeout_ms: 500,
            max_consecutive_bad_frames: 8,
        }
    }
}

/// Which control law to run, with its parameters. Variants are appended only (wire index).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub enum ControllerConfig {
    /// No law: every output at its safe value.
    Off,
    /// XY piezo stage: per-axis PI with anti-windup plus Bouc–Wen inverse feedforward (seed 1).
    PiezoStage(PiezoStageParams),
    /// PID on one loop, see [`PidParams`].
    Pid(PidParams),
    /// Fuzzy self-tuning PID (seed 5), see [`FuzzyPidParams`].
    FuzzyPid(FuzzyPidParams),
    /// Sliding mode with a boundary layer (seed 4), see [`SlidingModeParams`].
    SlidingMode(SlidingModeParams),
    /// Prandtl–Ishlinskii inverse feedforward plus PI (seed 5), see [`PrandtlIshlinskiiParams`].
    PrandtlIshlinskii(PrandtlIshlinskiiParams),
    /// Inner–outer cascade (seed 3), see [`CascadeParams`].
    Cascade(CascadeParams),
    /// Task-space control of a two-link arm (seed 2), see [`TaskSpaceParams`].
    TaskSpace(TaskSpaceParams),
    /// MLP inverse-model feedforward (seed 5), see [`MlpParams`].
    Mlp(MlpParams),
}

impl ControllerConfig {
    /// Check the law's parameters with the firmware's own limits (each law's `validate`, which
    /// the firmware runs on receipt): the first offending field, by its path within the law.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        match self {
            ControllerConfig::Off => Ok(()),
            ControllerConfig::PiezoStage(p) => p.validate(),
            ControllerConfig::Pid(p) => p.validate(),
            ControllerConfig::FuzzyPid(p) => p.validate(),
            ControllerConfig::SlidingMode(p) => p.validate(),
            ControllerConfig::PrandtlIshlinskii(p) => p.validate(),
            ControllerConfig::Cascade(p) => p.validate(),
            ControllerConfig::TaskSpace(p) => p.validate(),
            ControllerConfig::Mlp(p) => p.validate(),
        }
    }
}

/// Select and parameterise the firmware's control law.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct Configure {
    /// Link supervision.
    pub link: LinkConfig,
    /// The law and its parameters.
    pub controller: ControllerConfig,
}

/// Plant → firmware: one sample of the measured outputs and references.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct Sensor {
    /// Frame counter, +1 per control step; the Actuate answer carries the same value.
    pub seq: u32,
    /// Absolute sample time, in microseconds since the run started.
    pub t_us: u32,
    /// Measured outputs, in sensor counts (`sensor_lsb` of the configuration each).
    pub y: Channels,
    /// References, in the same counts as `y`.
    pub r: Channels,
}

/// Bit flags of an [`Actuate`] frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(transparent)]
pub struct ActuateFlags(pub u8);

impl ActuateFlags {
    /// Outputs are the safe values (link timeout, bad configuration or too many bad frames).
    pub const FAILSAFE: u8 = 0x01;
    /// At least one output was clamped at its limit.
    pub const SATURATED: u8 = 0x02;
    /// No law is configured yet.
    pub const NOT_CONFIGURED: u8 = 0x04;
    /// The Sensor frame did not fit the configured law (channel count).
    pub const BAD_INPUT: u8 = 0x08;

    /// True when every bit of `mask` is set.
    pub fn contains(self, mask: u8) -> bool {
        self.0 & mask == mask
    }
}

/// Firmware → plant: the outputs for the Sensor frame with the same `seq`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct Actuate {
    /// `seq` of the Sensor frame this answers.
    pub seq: u32,
    /// Outputs, in DAC counts (`dac_lsb` of the configuration each).
    pub u: Channels,
    /// Cost of the control step on the target, in cycles of [`Hello::cost_clock_hz`].
    pub cost: u32,
    /// [`ActuateFlags`].
    pub flags: ActuateFlags,
}

/// Link statistics kept by either side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct LinkCounters {
    /// Frames received and decoded.
    pub frames_ok: u32,
    /// Frames whose COBS stuffing was invalid.
    pub bad_cobs: u32,
    /// Frames whose CRC did not match.
    pub bad_crc: u32,
    /// Frames whose tag or body did not decode.
    pub bad_decode: u32,
    /// Frames longer than [`MAX_FRAME_LEN`].
    pub oversize: u32,
    /// Link timeouts.
    pub timeouts: u32,
    /// Entries into failsafe.
    pub failsafe_entries: u32,
}

impl LinkCounters {
    /// All bad frames, of every kind.
    pub fn bad_frames(&self) -> u32 {
        self.bad_cobs
            .saturating_add(self.bad_crc)
            .saturating_add(self.bad_decode)
            .saturating_add(self.oversize)
    }
}

/// Firmware state and link statistics; the answer to an accepted Configure, and sent on
/// entering failsafe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct Status {
    /// A law is configured.
    pub configured: bool,
    /// Outputs are held at their safe values.
    pub failsafe: bool,
    /// The firmware's link statistics.
    pub counters: LinkCounters,
}

/// What an [`ErrorReport`] is about. Variants are appended only (wire index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum ErrorCode {
    /// The peer's Hello has another protocol version or schema.
    VersionMismatch,
    /// A Configure field is out of range or not finite; `field` names it.
    BadConfiguration,
    /// A Sensor frame arrived before any Configure.
    NotConfigured,
    /// The Configure selects a law this build does not run.
    UnsupportedLaw,
}

/// Firmware → host: a refused request, naming the offending field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct ErrorReport {
    /// Kind of error.
    pub code: ErrorCode,
    /// Field path, e.g. `axes[1].kp_v_per_m`; empty when none applies.
    pub field: heapless::String<32>,
    /// Offending value, where one applies (NaN otherwise).
    pub value: f32,
}

impl ErrorReport {
    /// A report of `code` about `field` holding `value`.
    pub fn new(code: ErrorCode, field: &str, value: f32) -> Self {
        Self {
            code,
            field: truncated(field),
            value,
        }
    }
}

/// Any frame of the protocol.
// No allocator to box a Configure into on the MCU; one frame is decoded at a time, so its size
// is paid once.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Frame {
    /// See [`Hello`].
    Hello(Hello),
    /// See [`Configure`].
    Configure(Configure),
    /// See [`Sensor`].
    Sensor(Sensor),
    /// See [`Actuate`].
    Actuate(Actuate),
    /// See [`Status`].
    Status(Status),
    /// See [`ErrorReport`].
    Error(ErrorReport),
}

/// Why a frame could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncodeError {
    /// The body does not fit [`MAX_PAYLOAD_LEN`].
    PayloadTooLong,
    /// The output buffer is shorter than the encoded frame.
    BufferTooSmall,
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EncodeError::PayloadTooLong => {
                write!(f, "frame body longer than {MAX_PAYLOAD_LEN} bytes")
            }
            EncodeError::BufferTooSmall => write!(f, "output buffer too small for the frame"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for EncodeError {}

impl Frame {
    /// The explicit tag byte of this frame's kind.
    pub fn tag(&self) -> u8 {
        match self {
            Frame::Hello(_) => Hello::TAG,
            Frame::Configure(_) => Configure::TAG,
            Frame::Sensor(_) => Sensor::TAG,
            Frame::Actuate(_) => Actuate::TAG,
            Frame::Status(_) => Status::TAG,
            Frame::Error(_) => ErrorReport::TAG,
        }
    }

    /// Encode into `out` as a complete wire frame (COBS, ending in `0x00`); returns its length.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        match self {
            Frame::Hello(b) => encode_frame(b, out),
            Frame::Configure(b) => encode_frame(b, out),
            Frame::Sensor(b) => encode_frame(b, out),
            Frame::Actuate(b) => encode_frame(b, out),
            Frame::Status(b) => encode_frame(b, out),
            Frame::Error(b) => encode_frame(b, out),
        }
    }
}

/// The body of one frame kind, with that kind's tag byte.
pub trait FrameBody: Serialize {
    /// Tag byte of the kind on the wire.
    const TAG: u8;
}

/// `impl FrameBody` for each body type with its tag.
macro_rules! frame_bodies {
    ($($body:ty => $tag:expr),* $(,)?) => {
        $(impl FrameBody for $body {
            const TAG: u8 = $tag;
        })*
    };
}

frame_bodies!(
    Hello => TAG_HELLO,
    Configure => TAG_CONFIGURE,
    Sensor => TAG_SENSOR,
    Actuate => TAG_ACTUATE,
    Status => TAG_STATUS,
    ErrorReport => TAG_ERROR,
);

/// Encode `body` into `out` as a complete wire frame of its kind (COBS, ending in `0x00`);
/// returns its length. The same bytes as [`Frame::encode`] of that frame; a sender that builds
/// only some kinds (the firmware never sends Configure or Sensor) links only their encoders.
pub fn encode_frame<B: FrameBody>(body: &B, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut raw = [0u8; MAX_PAYLOAD_LEN];
    let (tag, rest) = raw.split_first_mut().ok_or(EncodeError::PayloadTooLong)?;
    *tag = B::TAG;
    // Leave two bytes for the CRC.
    let body_room = rest
        .len()
        .checked_sub(2)
        .and_then(|n| rest.get_mut(..n))
        .ok_or(EncodeError::PayloadTooLong)?;
    let body_len = encode_body(body, body_room).map_err(|_| EncodeError::PayloadTooLong)?;
    seal_frame(&mut raw, 1 + body_len, out)
}

/// Append the CRC to the `payload_len` bytes of `raw` (tag and body), COBS-stuff them into `out`.
fn seal_frame(
    raw: &mut [u8; MAX_PAYLOAD_LEN],
    payload_len: usize,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    let crc = CRC16.checksum(raw.get(..payload_len).ok_or(EncodeError::PayloadTooLong)?);
    raw.get_mut(payload_len..payload_len + 2)
        .ok_or(EncodeError::PayloadTooLong)?
        .copy_from_slice(&crc.to_le_bytes());
    let payload = raw
        .get(..payload_len + 2)
        .ok_or(EncodeError::PayloadTooLong)?;
    // encode_buf needs the worst-case room, checked here so that it cannot panic.
    if out.len() < corncobs::max_encoded_len(payload.len()) {
        return Err(EncodeError::BufferTooSmall);
    }
    // The count includes the terminating 0x00.
    Ok(corncobs::encode_buf(payload, out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_frame_len_covers_cobs_overhead() {
        assert!(MAX_FRAME_LEN >= corncobs::max_encoded_len(MAX_PAYLOAD_LEN));
    }

    #[test]
    fn fnv1a32_is_the_reference_hash() {
        assert_eq!(fnv1a32(b""), 0x811c_9dc5);
        assert_eq!(fnv1a32(b"a"), 0xe40c_292c);
        assert_eq!(fnv1a32(b"foobar"), 0xbf9c_f968);
    }
}
