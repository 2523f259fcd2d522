//! plantlab-firmware: the `no_std` controller crate.
//!
//! The same library runs on the microcontroller (the binaries in `src/bin/`) and in-process on
//! the host (`--firmware inproc`). Configuration (immutable, built from SI parameters and the
//! sample period) is kept apart from state (resettable); `step` never allocates, never panics on
//! any input, saturates all fixed-point arithmetic and keeps outputs within the configured limits.
//!
//! - [`fixed`]: the Q formats and saturating helpers.
//! - [`bouc_wen`]: fixed-point Bouc–Wen inverse feedforward.
//! - [`pi`]: PI with anti-windup.
//! - [`piezo_stage`]: the seed-1 XY stage law.
//! - [`loop_io`]: scaling and limits of the single-loop laws.
//! - [`pid`]: PID with filtered derivative on the measurement, anti-windup, bumpless gains.
//! - [`fuzzy_pid`]: the seed-5 fuzzy self-tuning PID (its three 7×7 rule tables).
//! - [`sliding_mode`]: sliding mode with a boundary layer on a second-order model (seed 4).
//! - [`play_operator`]: Prandtl–Ishlinskii model, its analytical inverse, and the inverse
//!   feedforward + PI law (seed 5), in fixed point.
//! - [`cascade`]: inner PD + outer PI cascade, torque or rotor PWM output (seed 3).
//! - [`task_space`], [`lugre`], [`rbf`]: the two-link arm's task-space laws (TJ, MTJ, computed
//!   torque) and their LuGre and adaptive-RBF friction compensators (seed 2).
//! - [`mlp`]: the seed-5 3-12-1 MLP inverse-model feedforward (weights from the host).
//! - [`fastmath`]: `f32` sin/cos and exp.
//! - [`controller`]: the [`controller::Controller`] trait and the run-time [`controller::Law`].
//! - [`app`]: handshake, configuration, lockstep and failsafe over any byte transport.
//! - `mps2` (bare-metal targets, feature `mps2`, on by default): UART, SysTick and the panic and
//!   fault handlers of QEMU's mps2-an386, for the binaries (a board binary turns it off).
#![no_std]
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing
)]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::indexing_slicing))]

#[cfg(test)]
extern crate std;

pub mod app;
pub mod bouc_wen;
pub mod cascade;
pub mod controller;
pub mod fastmath;
pub mod fixed;
pub mod fuzzy_pid;
pub mod loop_io;
pub mod lugre;
pub mod mlp;
#[cfg(all(target_os = "none", feature = "mps2"))]
pub mod mps2;
pub mod pi;
pub mod pid;
pub mod piezo_stage;
pub mod play_operator;
pub mod rbf;
pub mod sliding_mode;
pub mod task_space;
