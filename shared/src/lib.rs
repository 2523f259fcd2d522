//! plantlab-shared: the one wire protocol and the parameter types that the host, the plant
//! simulator and the firmware all use.
//!
//! - [`frame`]: the frames (Hello, Configure, Sensor, Actuate, Status, Error) and their encoding:
//!   a one-byte explicit tag, a postcard body and a CRC-16, COBS-framed with a `0x00` delimiter.
//! - [`decoder`]: a streaming decoder that takes bytes as they arrive and reports every bad frame.
//! - [`params`]: controller parameter structs in SI units (what `identify` writes and `Configure`
//!   carries).
//!
//! `no_std` unless the `std` feature is on; never allocates; never panics on any input.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing
)]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::indexing_slicing))]

pub mod decoder;
pub mod frame;
pub mod params;

pub use decoder::{DecodeError, FrameDecoder};
pub use frame::{
    encode_frame, Actuate, ActuateFlags, Channels, Configure, ControllerConfig, EncodeError,
    ErrorCode, ErrorReport, Frame, FrameBody, Hello, LinkConfig, Sensor, Status, MAX_CHANNELS,
    MAX_FRAME_LEN, MAX_PAYLOAD_LEN, PROTOCOL_VERSION, SCHEMA_HASH,
};
