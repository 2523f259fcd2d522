//! Identification: the seeds' optimisers and fits, and what they share.
//!
//! - [`search_space`]: parameter bounds and the result every optimiser returns.

pub mod search_space;
