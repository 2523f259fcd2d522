//! Plant models. Every plant advances under a zero-order-hold input and exposes its true outputs;
//! the sensor model ([`crate::sensor`]) turns those into counts.

pub mod piezo_stage;

use crate::sensor::SensorModel;
use serde::Deserialize;

/// A simulated plant.
pub trait Plant {
    /// Number of inputs (actuator channels).
    fn inputs(&self) -> usize;
    /// Number of outputs (sensor channels).
    fn outputs(&self) -> usize;
    /// Range every input is clamped to by the actuator, in the input's SI unit.
    fn input_limits(&self) -> (f64, f64);
    /// One DAC count, in the input's SI unit.
    fn dac_lsb(&self) -> f64;
    /// The sensor of every output.
    fn sensor(&self) -> &SensorModel;
    /// Hold inputs `u` (SI) for `dt_s` seconds.
    fn advance(&mut self, u: &[f64], dt_s: f64);
    /// True outputs (SI) now.
    fn outputs_si(&self, y: &mut [f64]);
}

/// A parameter out of range: which, its value, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("plant parameter `{field}` = {value}: {reason}")]
pub struct InvalidPlant {
    /// Field path, e.g. `effects.creep.tau_s`.
    pub field: &'static str,
    /// Offending value.
    pub value: f64,
    /// What the field must satisfy.
    pub reason: &'static str,
}

impl InvalidPlant {
    /// A report about `field`.
    pub fn new(field: &'static str, value: f64, reason: &'static str) -> Self {
        Self {
            field,
            value,
            reason,
        }
    }
}

/// Errors loading a plant description.
#[derive(Debug, thiserror::Error)]
pub enum PlantFileError {
    /// The TOML does not parse or does not fit the plant's parameters.
    #[error("{path}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// A known name or kind that is not one of the plants.
    #[error("unknown plant `{0}`: known plants are {known}", known = KNOWN_PLANTS.join(", "))]
    Unknown(String),
    /// A parameter out of range.
    #[error("{path}: {source}")]
    Invalid {
        /// The file.
        path: String,
        /// Which parameter.
        source: InvalidPlant,
    },
}

/// Seed plant names, which are also the `kind` values of plant TOML files.
pub const KNOWN_PLANTS: &[&str] = &["piezo_stage"];

/// A plant description as TOML: `kind` plus the kind's parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantSpec {
    /// See [`piezo_stage::PiezoStageParams`].
    PiezoStage(piezo_stage::PiezoStageParams),
}

impl PlantSpec {
    /// The seed plant called `name` with its default parameters.
    pub fn by_name(name: &str) -> Result<Self, PlantFileError> {
        match name {
            "piezo_stage" => Ok(PlantSpec::PiezoStage(piezo_stage::PiezoStageParams::seed1())),
            other => Err(PlantFileError::Unknown(other.to_string())),
        }
    }

    /// Parse TOML text (`path` only names it in errors).
    ///
    /// `kind` is read first and then blanked out (keeping line numbers), so that the kind's
    /// parameters deserialize directly and errors keep their exact line and column (an
    /// internally tagged serde enum would buffer the document and lose them).
    pub fn from_toml(text: &str, path: &str) -> Result<Self, PlantFileError> {
        #[derive(Deserialize)]
        struct KindOnly {
            kind: String,
        }
        let kind = parse::<KindOnly>(text, path)?.kind;
        let body: String = text
            .lines()
            .map(|l| if is_kind_line(l) { "" } else { l })
            .collect::<Vec<_>>()
            .join("\n");
        let spec = match kind.as_str() {
            "piezo_stage" => PlantSpec::PiezoStage(parse(&body, path)?),
            other => return Err(PlantFileError::Unknown(other.to_string())),
        };
        spec.validate().map_err(|source| PlantFileError::Invalid {
            path: path.to_string(),
            source,
        })?;
        Ok(spec)
    }

    /// Check every parameter.
    pub fn validate(&self) -> Result<(), InvalidPlant> {
        match self {
            PlantSpec::PiezoStage(p) => p.validate(),
        }
    }
}

/// The top-level `kind = …` line (before any `[table]` header, which TOML requires of it).
fn is_kind_line(line: &str) -> bool {
    line.trim_start()
        .strip_prefix("kind")
        .is_some_and(|rest| rest.trim_start().starts_with('='))
}

/// Deserialize `text` as `T`, with file:line:column on error.
fn parse<T: serde::de::DeserializeOwned>(text: &str, path: &str) -> Result<T, PlantFileError> {
    toml::from_str(text).map_err(|e| {
        let (line, column) = e
            .span()
            .map(|s| line_column(text, s.start))
            .unwrap_or((1, 1));
        PlantFileError::Syntax {
            path: path.to_string(),
            line,
            column,
            message: e.message().to_string(),
        }
    })
}

/// 1-based line and column of byte offset `at` in `text`.
pub fn line_column(text: &str, at: usize) -> (usize, usize) {
    let before = &text[..at.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_errors_give_line_and_column() {
        let text = "kind = \"piezo_stage\"\nresonance_hz = \"fast\"\n";
        match PlantSpec::from_toml(text, "stage.toml") {
            Err(PlantFileError::Syntax { line, column, .. }) => {
                assert_eq!(line, 2);
                assert!(column >= 1);
            }
            other => panic!("{other:?}"),
        }
        let err = PlantSpec::by_name("pendulum").unwrap_err().to_string();
        assert!(err.contains("piezo_stage"), "{err}");
    }

    #[test]
    fn seed_plant_round_trips_through_toml() {
        let PlantSpec::PiezoStage(p) = PlantSpec::by_name("piezo_stage").unwrap();
        let mut text = toml::to_string(&p).unwrap();
        text.insert_str(0, "kind = \"piezo_stage\"\n");
        let back = PlantSpec::from_toml(&text, "x.toml").unwrap();
        assert_eq!(back, PlantSpec::PiezoStage(p));
    }
}
