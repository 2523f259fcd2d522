//! Identification: the seeds' optimisers and fits, and what they share.
//!
//! - [`search_space`]: parameter bounds and the result every optimiser returns.
//! - [`excitation`]: steps, chirps, random-phase multisines, PRBS.
//! - [`ga`]: the real-coded genetic algorithm of seeds 4 and 5.
//! - [`metrics`]: RE %, RMSE, MAE and the checks every fit makes on its data.
//! - [`progress`]: progress bars shown only on a terminal.

pub mod arx;
pub mod commands;
pub mod excitation;
pub mod frf;
pub mod ga;
pub mod metrics;
pub mod progress;
pub mod search_space;
pub mod transfer_function;
