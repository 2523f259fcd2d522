//! plantlab-host: the `plantlab` command line and its library.
//!
//! - [`demo`]: the main job, the seed-1 piezo-stage experiment closed loop.
//! - [`mod@bench`]: the benchmarks behind `plantlab bench`.
//! - [`plot`]: SVG figures.

pub mod bench;
pub mod demo;
pub mod plot;
