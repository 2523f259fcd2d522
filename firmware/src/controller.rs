//! The `Controller` trait every control law implements, and the run-time law selection.

use crate::cascade::Cascade;
use crate::fuzzy_pid::FuzzyPid;
use crate::mlp::Mlp;
use crate::pid::Pid;
use crate::piezo_stage::PiezoStage;
use crate::play_operator::PrandtlIshlinskii;
use crate::sliding_mode::SlidingMode;
use crate::task_space::TaskSpace;
use plantlab_shared::{Channels, ControllerConfig, ErrorReport};

/// Result flags of one control step (a subset of [`plantlab_shared::ActuateFlags`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepFlags {
    /// An output was clamped at its limit.
    pub saturated: bool,
    /// The inputs did not fit the law (too few channels), or the step overflowed to a
    /// non-finite value (the law restarts from its initial state); outputs are safe.
    pub bad_input: bool,
}

impl StepFlags {
    /// Unusable inputs (or a non-finite step): safe outputs.
    pub const BAD_INPUT: Self = Self {
        saturated: false,
        bad_input: true,
    };
}

/// A control law: immutable configuration built from SI parameters and the sample period,
/// apart from a resettable state. `step` never allocates and never panics; its outputs are
/// always within the configured limits.
pub trait Controller {
    /// One control step: measurements `y` and references `r` in sensor counts, outputs written
    /// to `u` in DAC counts.
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags;
    /// Write the safe outputs (failsafe) to `u`.
    fn safe_output(&self, u: &mut Channels);
    /// Return the state to its initial value; the configuration stays.
    fn reset(&mut self);
}

/// Declares [`Law`], its construction from a [`ControllerConfig`] and its dispatch, one line a
/// law, so that adding a law cannot forget one of the four matches.
macro_rules! laws {
    ($($(#[$doc:meta])* $variant:ident($law:ty),)*) => {
        /// The law the firmware runs, chosen by a Configure frame.
        // No allocator to box into; the one `Law` lives inside the `App`, so the size is paid
        // once.
        #[allow(clippy::large_enum_variant)]
        #[derive(Debug, Clone, PartialEq, Default)]
        pub enum Law {
            /// Not configured: no outputs.
            #[default]
            Off,
            $($(#[$doc])* $variant($law),)*
        }

        impl Law {
            /// Build the law a Configure selects, or report the offending field.
            pub fn from_config(config: &ControllerConfig) -> Result<Self, ErrorReport> {
                match config {
                    ControllerConfig::Off => Ok(Law::Off),
                    $(ControllerConfig::$variant(p) => <$law>::new(p).map(Law::$variant),)*
                }
            }
        }

        impl Controller for Law {
            fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
                match self {
                    Law::Off => {
                        u.clear();
                        StepFlags::default()
                    }
                    $(Law::$variant(c) => c.step(y, r, u),)*
                }
            }

            fn safe_output(&self, u: &mut Channels) {
                match self {
                    Law::Off => u.clear(),
                    $(Law::$variant(c) => c.safe_output(u),)*
                }
            }

            fn reset(&mut self) {
                match self {
                    Law::Off => {}
                    $(Law::$variant(c) => c.reset(),)*
                }
            }
        }

        /// Number of [`ControllerConfig`] variants this build runs (`Off` included).
        const LAW_COUNT: u32 = 1 $(+ { let _ = stringify!($variant); 1 })*;
    };
}

laws! {
    /// XY piezo stage, see [`PiezoStage`].
    PiezoStage(PiezoStage),
    /// PID on one loop, see [`Pid`].
    Pid(Pid),
    /// Fuzzy self-tuning PID, see [`FuzzyPid`].
    FuzzyPid(FuzzyPid),
    /// Sliding mode, see [`SlidingMode`].
    SlidingMode(SlidingMode),
    /// Prandtl–Ishlinskii inverse feedforward + PI, see [`PrandtlIshlinskii`].
    PrandtlIshlinskii(PrandtlIshlinskii),
    /// Inner–outer cascade, see [`Cascade`].
    Cascade(Cascade),
    /// Task-space control of a two-link arm, see [`TaskSpace`].
    TaskSpace(TaskSpace),
    /// MLP inverse-model feedforward, see [`Mlp`].
    Mlp(Mlp),
}

/// [`plantlab_shared::Hello::capabilities`] bits of the laws this build runs: bit `i` for the
/// `i`-th [`ControllerConfig`] variant.
pub const CAPABILITIES: u32 = (1 << LAW_COUNT) - 1;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_law_is_a_capability() {
        assert_eq!(CAPABILITIES, 0b1_1111_1111);
    }
}
