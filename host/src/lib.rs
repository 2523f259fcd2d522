//! plantlab-host: the `plantlab` command line and its library.
//!
//! - [`demo`]: the main job, the seed-1 piezo-stage experiment closed loop.
//! - [`mod@bench`]: the benchmarks behind `plantlab bench`.
//! - [`plot`]: SVG figures.
//! - [`table`]: numeric tables read from data files, with file:line:column errors.
//! - [`identify`]: identification methods and their search spaces.
//! - [`diagnose`]: the sim-to-real gap diagnosis.

pub mod bench;
pub mod demo;
pub mod diagnose;
pub mod identify;
pub mod plot;
pub mod table;
