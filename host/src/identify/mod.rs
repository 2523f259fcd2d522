//! Identification: the seeds' optimisers and fits, and what they share.
//!
//! - [`search_space`]: parameter bounds and the result every optimiser returns.
//! - [`pso`]: particle swarm optimisation (seed 1).
//! - [`refine`]: Nelder–Mead refinement of a global optimum.
//! - [`bouc_wen`]: the Bouc–Wen benchmark's model, simulator and grey-box fit.
//! - [`emps`]: the EMPS benchmark's closed loop and friction identification.
//! - [`lugre`]: LuGre friction and its seed-2 identification problems.
//! - [`cfa`], [`gso`]: Cuttlefish and Glowworm swarm optimisers (seed 2).
//! - [`cli`]: the `plantlab identify` subcommands.

pub mod bouc_wen;
pub mod cfa;
pub mod cli;
pub mod emps;
pub mod gso;
pub mod lugre;
pub mod pso;
pub mod refine;
pub mod search_space;
