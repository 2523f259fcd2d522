//! plantlab-host: the `plantlab` command line and its library.
//!
//! - [`demo`]: the main job, the seed-1 piezo-stage experiment closed loop.
//! - [`mod@bench`]: the benchmarks behind `plantlab bench`.
//! - [`law_cost`]: every control law driven by a scripted Sensor sequence, and its step cost.
//! - [`plot`]: SVG figures.
//! - [`tuning`]: tuning rules (Ziegler–Nichols).
//! - [`table`]: numeric tables read from data files, with file:line:column errors.
//! - [`hil`]: `plantlab hil`, one HIL run of any plant with effects and faults.
//! - [`identify`]: identification methods and their search spaces.
//! - [`diagnose`]: the sim-to-real gap diagnosis.
//! - [`reproduce`]: each seed paper's study end to end, as a report with plots.

pub mod bench;
pub mod demo;
pub mod diagnose;
pub mod hil;
pub mod identify;
pub mod law_cost;
pub mod plot;
pub mod reproduce;
pub mod table;
pub mod tuning;
