//! plantlab-hil: the plant simulator side of hardware-in-the-loop testing.
//!
//! - [`plant`]: plant models (the seed-1 XY piezo stage so far) with switchable truth effects,
//!   described in TOML.
//! - [`sensor`]: seeded sensor noise and quantisation.
//! - [`transport`]: byte transports to the firmware — in-process, TCP (QEMU), serial.
//! - [`link`]: frames over a transport, handshake and configuration.
//! - [`runner`]: the lockstep runner and its statistics.
//! - [`record`]: runs as CSV.
//! - [`qemu`]: building the MCU image and running it under QEMU.
//! - [`session`]: choosing, opening and running a firmware.

pub mod link;
pub mod plant;
pub mod qemu;
pub mod record;
pub mod runner;
pub mod sensor;
pub mod session;
pub mod transport;
