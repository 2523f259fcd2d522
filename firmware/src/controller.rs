//! The `Controller` trait every control law implements, and the run-time law selection.

use crate::piezo_stage::PiezoStage;
use plantlab_shared::{Channels, ControllerConfig, ErrorReport};

/// Result flags of one control step (a subset of [`plantlab_shared::ActuateFlags`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepFlags {
    /// An output was clamped at its limit.
    pub saturated: bool,
    /// The inputs did not fit the law (too few channels); outputs are safe.
    pub bad_input: bool,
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

/// The law the firmware runs, chosen by a Configure frame.
// No allocator to box into; the one `Law` lives inside the `App`, so the size is paid once.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Law {
    /// Not configured: no outputs.
    #[default]
    Off,
    /// XY piezo stage, see [`PiezoStage`].
    PiezoStage(PiezoStage),
}

/// [`plantlab_shared::Hello::capabilities`] bits of the laws this build runs.
pub const CAPABILITIES: u32 = (1 << 0) | (1 << 1);

impl Law {
    /// Build the law a Configure selects, or report the offending field.
    pub fn from_config(config: &ControllerConfig) -> Result<Self, ErrorReport> {
        match config {
            ControllerConfig::Off => Ok(Law::Off),
            ControllerConfig::PiezoStage(p) => PiezoStage::new(p).map(Law::PiezoStage),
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
            Law::PiezoStage(c) => c.step(y, r, u),
        }
    }

    fn safe_output(&self, u: &mut Channels) {
        match self {
            Law::Off => u.clear(),
            Law::PiezoStage(c) => c.safe_output(u),
        }
    }

    fn reset(&mut self) {
        match self {
            Law::Off => {}
            Law::PiezoStage(c) => c.reset(),
        }
    }
}
