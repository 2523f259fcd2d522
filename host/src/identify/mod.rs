//! Identification: the seeds' optimisers and fits, and what they share.
//!
//! - [`search_space`]: parameter bounds and the result every optimiser returns.
//! - [`pso`]: particle swarm optimisation (seed 1).
//! - [`refine`]: Nelder–Mead refinement of a global optimum.

pub mod pso;
pub mod refine;
pub mod search_space;
