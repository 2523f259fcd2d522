//! Nominal models: a transfer function from TOML (continuous, discretised exactly under a
//! zero-order hold, or discrete), or `linear`, fitted by the tool with its order chosen on
//! validation error.

use super::data::Record;
use super::model::{fit, Model, Scales, Structure, REFINE_PASSES};
use super::seed::SeedNominal;
use super::NominalSpec;
use nalgebra::DMatrix;
use plantlab_hil::plant::{line_column, PlantFileError, PlantSpec, KNOWN_PLANTS};
use rustfft::num_complex::Complex64;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// What is wrong with a nominal model file.
#[derive(Debug, thiserror::Error)]
pub enum NominalError {
    /// The file could not be read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error (in the message, not chained, so that it is said once).
        error: std::io::Error,
    },
    /// The TOML does not parse or lacks a field.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser says.
        message: String,
    },
    /// A field has a value the model cannot have.
    #[error("{path}: field `{field}`: {message}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The nominal's free run diverges on the data (an unstable or integrating plant).
    #[error("{0}: the nominal's free run diverges on the data; an unstable or integrating plant needs the loop it was recorded in (reference and controller), which this diagnosis does not simulate: record an open-loop stable output (e.g. velocity instead of position)")]
    Diverges(String),
    /// A seed plant's file that does not describe a usable plant (the message names the file
    /// and the parameter), or a channel the plant does not have.
    #[error("{0}")]
    Plant(String),
    /// No linear model could be fitted.
    #[error("{0}: no stable linear model fits the training part")]
    NoFit(String),
}

/// A transfer-function nominal file. Its `[fit]` table (written by `plantlab identify`: the
/// fit's source and figures) is accepted and ignored; any other unknown field is refused.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TransferFunctionToml {
    kind: String,
    num: Vec<f64>,
    den: Vec<f64>,
    dt: Option<f64>,
    #[serde(default, rename = "fit")]
    _fit: Option<toml::Value>,
}

/// A discrete transfer function in powers of z⁻¹: `num[0] + num[1] z⁻¹ + …` over `1 + den[1] z⁻¹ + …`.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteTf {
    /// Numerator coefficients, powers of z⁻¹ from 0.
    pub num: Vec<f64>,
    /// Denominator coefficients, `den[0] = 1`.
    pub den: Vec<f64>,
}

impl DiscreteTf {
    /// The largest magnitude of the poles (the roots of `den` in z, [`polynomial_roots`]);
    /// `None` when they cannot be computed. Above 1 the model is unstable.
    pub fn largest_pole_magnitude(&self) -> Option<f64> {
        if self.den.len() < 2 {
            return Some(0.0);
        }
        let poles = polynomial_roots(&self.den)?;
        Some(poles.iter().map(|z| z.norm()).fold(0.0, f64::max))
    }

    /// The response to `u` from rest.
    pub fn simulate(&self, u: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; u.len()];
        for k in 0..u.len() {
            let forced: f64 = self
                .num
                .iter()
                .take(k + 1)
                .enumerate()
                .map(|(j, b)| b * u[k - j])
                .sum();
            let free: f64 = self
                .den
                .iter()
                .take(k + 1)
                .enumerate()
                .skip(1)
                .map(|(i, a)| a * y[k - i])
                .sum();
            y[k] = forced - free;
        }
        y
    }
}

/// A continuous transfer function `num(s)/den(s)`, descending powers of s (proper).
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousTf {
    /// Numerator coefficients.
    pub num: Vec<f64>,
    /// Denominator coefficients.
    pub den: Vec<f64>,
}

impl ContinuousTf {
    /// Discretised at `dt_s` for an input that moves as `intersample` says ([`discretise`]).
    pub fn discretise(&self, dt_s: f64, intersample: Intersample) -> Result<DiscreteTf, String> {
        discretise(&self.num, &self.den, dt_s, intersample)
    }
}

/// Iterations the Schur decomposition of a companion matrix may take: a decomposition of user
/// data never runs unbounded.
const SCHUR_MAX_ITERATIONS: usize = 10_000;

/// The roots of the polynomial `p` (descending powers, `p[0] ≠ 0`), the eigenvalues of its
/// companion matrix by a Schur decomposition with an iteration limit; `None` when `p` has no
/// leading coefficient or a non-finite one, or the decomposition does not converge.
pub fn polynomial_roots(p: &[f64]) -> Option<Vec<Complex64>> {
    let n = p.len().checked_sub(1)?;
    if p[0] == 0.0 || p.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let companion = DMatrix::from_fn(n, n, |i, j| {
        if i == 0 {
            -p[j + 1] / p[0]
        } else {
            f64::from(u8::from(j + 1 == i))
        }
    });
    let schur = nalgebra::Schur::try_new(companion, f64::EPSILON, SCHUR_MAX_ITERATIONS)?;
    Some(schur.complex_eigenvalues().iter().copied().collect())
}

/// Faddeev–LeVerrier (exact for the small orders of a nominal): the characteristic polynomial
/// of a square matrix `a` (descending, leading 1) and the matrices `N_k` of the adjugate
/// `adj(sI − a) = Σ N_k s^(n−1−k)`.
fn faddeev_leverrier(a: &DMatrix<f64>) -> (Vec<f64>, Vec<DMatrix<f64>>) {
    let n = a.nrows();
    let mut c = vec![1.0];
    let mut adjugate = Vec::with_capacity(n);
    let mut m = DMatrix::<f64>::zeros(n, n);
    for k in 1..=n {
        m = a * &m + DMatrix::<f64>::identity(n, n) * c[k - 1];
        let ck = -(a * &m).trace() / k as f64;
        c.push(ck);
        adjugate.push(m.clone());
    }
    (c, adjugate)
}

/// Characteristic polynomial coefficients (descending, leading 1) of a square matrix.
fn char_poly(a: &DMatrix<f64>) -> Vec<f64> {
    faddeev_leverrier(a).0
}

/// The transfer function `c·(sI − a)⁻¹·b` of a single-input single-output state-space model,
/// as continuous `(num, den)` in descending powers of s (`den` monic, of the state's order;
/// `num` one degree lower).
pub fn state_space_tf(a: &DMatrix<f64>, b: &[f64], c: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (den, adjugate) = faddeev_leverrier(a);
    let (b, c) = (
        DMatrix::from_column_slice(b.len(), 1, b),
        DMatrix::from_row_slice(1, c.len(), c),
    );
    let num = adjugate.iter().map(|n| (&c * n * &b)[(0, 0)]).collect();
    (num, den)
}

/// How the input moves between its samples: what a continuous nominal is discretised under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Intersample {
    /// Held over each sample period (a DAC, a stepped or PWM-averaged drive).
    Zoh,
    /// Linear between samples (a first-order, triangle hold).
    Foh,
    /// Smooth and band-limited well below the Nyquist frequency (a generator's multisine,
    /// filtered noise): the discrete model matches the continuous response over the band.
    Bandlimited,
}

impl Intersample {
    /// Every kind, the simplest first (the order ties are broken in).
    pub const ALL: [Intersample; 3] =
        [Intersample::Zoh, Intersample::Foh, Intersample::Bandlimited];

    /// The contract's name.
    pub fn name(self) -> &'static str {
        match self {
            Intersample::Zoh => "zoh",
            Intersample::Foh => "foh",
            Intersample::Bandlimited => "bandlimited",
        }
    }
}

impl std::str::FromStr for Intersample {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Intersample::ALL
            .into_iter()
            .find(|i| i.name() == s)
            .ok_or_else(|| {
                format!("`{s}` is not an intersample behaviour: use zoh, foh or bandlimited")
            })
    }
}

/// Highest frequency, as a share of the Nyquist frequency, over which the band-limited
/// discretisation matches the continuous response.
const BANDLIMITED_SHARE_OF_NYQUIST: f64 = 0.5;
/// Frequencies of that match.
const BANDLIMITED_GRID: usize = 256;

/// Exact zero-order-hold discretisation of the continuous `num(s)/den(s)` (descending powers of s,
/// proper) at period `dt_s`.
pub fn zoh_discretise(num: &[f64], den: &[f64], dt_s: f64) -> Result<DiscreteTf, String> {
    discretise(num, den, dt_s, Intersample::Zoh)
}

/// The continuous `num(s)/den(s)` (descending powers of s, proper) discretised at period `dt_s`
/// for an input that moves as `intersample` says between samples: exact for a held and for a
/// linear input; for a band-limited one, the poles mapped exactly and the numerator fitted by
/// least squares to the continuous frequency response up to half the Nyquist frequency.
pub fn discretise(
    num: &[f64],
    den: &[f64],
    dt_s: f64,
    intersample: Intersample,
) -> Result<DiscreteTf, String> {
    let lead = *den.first().ok_or("`den` is empty")?;
    if lead == 0.0 {
        return Err("leading `den` coefficient is 0".into());
    }
    let n = den.len() - 1;
    if num.len() > den.len() {
        return Err(format!(
            "improper: numerator degree {} above denominator degree {n}",
            num.len() - 1
        ));
    }
    let a: Vec<f64> = den.iter().map(|v| v / lead).collect();
    let mut b = vec![0.0; den.len() - num.len()];
    b.extend(num.iter().map(|v| v / lead));
    if n == 0 {
        return Ok(DiscreteTf {
            num: vec![b[0]],
            den: vec![1.0],
        });
    }
    // Controllable canonical form of the strictly proper part plus the feedthrough, augmented
    // with the input and its slope: exp of [[A, B, 0], [0, 0, 1], [0, 0, 0]]·dt gives the
    // transition, the held input's and the slope's integrals.
    let d = b[0];
    let c: Vec<f64> = (1..=n).map(|i| b[i] - d * a[i]).collect();
    let mut big = DMatrix::<f64>::zeros(n + 2, n + 2);
    for j in 0..n {
        big[(0, j)] = -a[j + 1] * dt_s;
    }
    for i in 1..n {
        big[(i, i - 1)] = dt_s;
    }
    big[(0, n)] = dt_s;
    big[(n, n + 1)] = dt_s;
    let e = big.exp();
    let ad = e.view((0, 0), (n, n)).into_owned();
    let held = e.view((0, n), (n, 1)).into_owned();
    let cd = DMatrix::from_row_slice(1, n, &c);
    let den_z = char_poly(&ad);
    if intersample == Intersample::Bandlimited {
        let num_z = bandlimited_numerator(&a, &b, &den_z, dt_s)?;
        return Ok(DiscreteTf {
            num: num_z,
            den: den_z,
        });
    }
    // A linear input: x_{k+1} = Ad x_k + Γ1 u_k + Γ2 (u_{k+1} − u_k) with Γ2 the slope's
    // integral over dt; in w = x − Γ2 u it is causal with input matrix Ad Γ2 + Γ1 − Γ2 and
    // feedthrough d + C Γ2.
    let (input, feedthrough) = match intersample {
        Intersample::Foh => {
            let g2 = e.view((0, n + 1), (n, 1)).into_owned() / dt_s;
            (&ad * &g2 + &held - &g2, d + (&cd * &g2)[(0, 0)])
        }
        _ => (held, d),
    };
    // Markov parameters h_0 = d, h_k = C Ad^{k-1} B; numerator = den * h truncated at order n.
    let mut h = vec![feedthrough];
    let mut x = input;
    for _ in 1..=n {
        h.push((&cd * &x)[(0, 0)]);
        x = &ad * x;
    }
    let num_z = (0..=n)
        .map(|k| (0..=k).map(|i| den_z[i] * h[k - i]).sum())
        .collect();
    Ok(DiscreteTf {
        num: num_z,
        den: den_z,
    })
}

/// The numerator (powers of z⁻¹, degree of `den_z`) whose ratio to `den_z` best matches, by
/// least squares over frequencies up to [`BANDLIMITED_SHARE_OF_NYQUIST`] of the Nyquist
/// frequency, the continuous `b(s)/a(s)` (monic, descending powers, same length).
fn bandlimited_numerator(
    a: &[f64],
    b: &[f64],
    den_z: &[f64],
    dt_s: f64,
) -> Result<Vec<f64>, String> {
    let n = den_z.len() - 1;
    let poly = |p: &[f64], s: Complex64| {
        p.iter()
            .fold(Complex64::new(0.0, 0.0), |acc, c| acc * s + c)
    };
    let w_max = BANDLIMITED_SHARE_OF_NYQUIST * std::f64::consts::PI / dt_s;
    let mut x = DMatrix::<f64>::zeros(2 * BANDLIMITED_GRID, n + 1);
    let mut t = nalgebra::DVector::<f64>::zeros(2 * BANDLIMITED_GRID);
    for g in 0..BANDLIMITED_GRID {
        let w = w_max * g as f64 / (BANDLIMITED_GRID - 1) as f64;
        let s = Complex64::new(0.0, w);
        let target = poly(b, s) / poly(a, s);
        let zinv = Complex64::from_polar(1.0, -w * dt_s);
        let denominator = den_z
            .iter()
            .rev()
            .fold(Complex64::new(0.0, 0.0), |acc, c| acc * zinv + c);
        for i in 0..=n {
            let basis = zinv.powi(i as i32) / denominator;
            x[(2 * g, i)] = basis.re;
            x[(2 * g + 1, i)] = basis.im;
        }
        t[2 * g] = target.re;
        t[2 * g + 1] = target.im;
    }
    let svd = x.svd(true, true);
    let solution = svd
        .solve(&t, 1e-12)
        .map_err(|e| format!("band-limited discretisation: {e}"))?;
    Ok(solution.iter().copied().collect())
}

fn read_text(path: &Path) -> Result<String, NominalError> {
    std::fs::read_to_string(path).map_err(|error| NominalError::Io {
        path: path.to_owned(),
        error,
    })
}

/// `text` (of `path`) as `T`, with file:line:column on error.
fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, path: &Path) -> Result<T, NominalError> {
    toml::from_str(text).map_err(|e| {
        let (line, column) = e.span().map_or((1, 1), |s| line_column(text, s.start));
        NominalError::Parse {
            path: path.to_owned(),
            line,
            column,
            message: e.message().to_owned(),
        }
    })
}

/// Read a nominal model TOML: a transfer function (discretised at `dt_s`), or a seed plant's
/// `kind` with its parameters, diagnosed on `channel` (see [`SeedNominal::new`]).
pub fn read_nominal(
    path: &Path,
    dt_s: f64,
    channel: Option<usize>,
) -> Result<NominalSpec, NominalError> {
    #[derive(Deserialize)]
    struct KindOnly {
        kind: String,
    }
    let text = read_text(path)?;
    let kind = parse_toml::<KindOnly>(&text, path)?.kind;
    if !KNOWN_PLANTS.contains(&kind.as_str()) {
        return transfer_function_nominal(&text, path, dt_s);
    }
    let name = path.display().to_string();
    let spec = PlantSpec::from_toml(&text, &name).map_err(|e| match e {
        PlantFileError::Syntax {
            line,
            column,
            message,
            ..
        } => NominalError::Parse {
            path: path.to_owned(),
            line,
            column,
            message,
        },
        other => NominalError::Plant(other.to_string()),
    })?;
    Ok(NominalSpec::SeedPlant(Box::new(SeedNominal::new(
        spec, channel, &name,
    )?)))
}

/// The transfer function of TOML `text` (of `path`), discretised at `dt_s` (a continuous one
/// under a zero-order hold).
pub fn transfer_function_of(
    text: &str,
    path: &Path,
    dt_s: f64,
) -> Result<DiscreteTf, NominalError> {
    match transfer_function_form(text, path, dt_s)? {
        TfForm::Continuous(c) => {
            c.discretise(dt_s, Intersample::Zoh)
                .map_err(|message| NominalError::Field {
                    path: path.to_owned(),
                    field: "den".into(),
                    message,
                })
        }
        TfForm::Discrete(d) => Ok(d),
    }
}

/// A transfer-function file's model: discrete (it states its `dt`) or continuous.
enum TfForm {
    Discrete(DiscreteTf),
    Continuous(ContinuousTf),
}

/// The nominal of transfer-function TOML `text` (of `path`) for data sampled every `dt_s`: a
/// discrete one as given, a continuous one kept continuous (discretised once the input's
/// intersample behaviour is known, [`ContinuousTf::discretise`]).
pub fn transfer_function_nominal(
    text: &str,
    path: &Path,
    dt_s: f64,
) -> Result<NominalSpec, NominalError> {
    Ok(match transfer_function_form(text, path, dt_s)? {
        TfForm::Discrete(d) => NominalSpec::TransferFunction(d),
        TfForm::Continuous(c) => NominalSpec::Continuous(c),
    })
}

fn transfer_function_form(text: &str, path: &Path, dt_s: f64) -> Result<TfForm, NominalError> {
    let parsed: TransferFunctionToml = parse_toml(text, path)?;
    let field = |field: &str, message: String| NominalError::Field {
        path: path.to_owned(),
        field: field.into(),
        message,
    };
    if parsed.kind != "transfer_function" {
        return Err(field(
            "kind",
            format!(
                "`{}` is not a nominal kind; use \"transfer_function\", a seed plant ({}) or `--nominal linear`",
                parsed.kind,
                KNOWN_PLANTS.join(", ")
            ),
        ));
    }
    for (name, v) in [("num", &parsed.num), ("den", &parsed.den)] {
        if v.is_empty() || v.iter().any(|x| !x.is_finite()) {
            return Err(field(
                name,
                "must be a non-empty list of finite numbers".into(),
            ));
        }
    }
    match parsed.dt {
        Some(dt) => {
            if ((dt - dt_s) / dt_s).abs() > 1e-3 {
                return Err(field(
                    "dt",
                    format!("{dt} s, but the data are sampled every {dt_s} s"),
                ));
            }
            if parsed.den[0] == 0.0 {
                return Err(field("den", "den[0] must not be 0".into()));
            }
            let d0 = parsed.den[0];
            Ok(TfForm::Discrete(DiscreteTf {
                num: parsed.num.iter().map(|v| v / d0).collect(),
                den: parsed.den.iter().map(|v| v / d0).collect(),
            }))
        }
        None => {
            let c = ContinuousTf {
                num: parsed.num,
                den: parsed.den,
            };
            // Refused now, with the file, if it cannot be discretised at all.
            c.discretise(dt_s, Intersample::Zoh)
                .map_err(|m| field("den", m))?;
            Ok(TfForm::Continuous(c))
        }
    }
}

/// The nominal as a model of the common family (no constant term: the user's model has none).
pub fn tf_model(tf: &DiscreteTf, scales: &Scales) -> Model {
    let delay = tf.num.iter().position(|v| *v != 0.0).unwrap_or(0);
    let nb = tf.num.len().saturating_sub(delay).max(1);
    let na = tf.den.len() - 1;
    let mut structure = Structure::linear(na, nb, delay);
    structure.bias = false;
    let mut theta: Vec<f64> = tf.den[1..].iter().map(|a| -a).collect();
    theta.extend((0..nb).map(|j| tf.num.get(delay + j).copied().unwrap_or(0.0)));
    Model {
        structure,
        theta,
        scales: *scales,
    }
}

/// Refinement passes of the `linear` nominal's fits (more than an augmentation's: they start
/// from the equation-error fit alone, with no nominal's poles to start from).
const NOMINAL_PASSES: usize = 4 * REFINE_PASSES;

/// Highest order the `linear` nominal tries.
pub const MAX_LINEAR_ORDER: usize = 6;

/// Fraction of the training part that validates the order choice.
const VALIDATION_FRACTION: f64 = 0.25;

/// Relative validation error within which the lower order is preferred.
const ORDER_TOLERANCE: f64 = 0.02;

/// Share of an input's consecutive samples that repeat exactly above which it is held between
/// its changes (a stepped or zero-order-held drive): a sampled smooth signal never repeats.
const HELD_REPEAT_SHARE: f64 = 0.5;

/// Whether the input `u` is held between its changes (see [`HELD_REPEAT_SHARE`]).
pub fn input_is_held(u: &[f64]) -> bool {
    let repeats = u.windows(2).filter(|w| w[0] == w[1]).count();
    repeats as f64 >= HELD_REPEAT_SHARE * u.len().saturating_sub(1) as f64
}

/// The intersample behaviours a nominal is tried under on `train`: the one `given`, a held
/// input's zero-order hold, or every kind.
pub fn intersample_candidates(train: &Record, given: Option<Intersample>) -> Vec<Intersample> {
    match given {
        Some(i) => vec![i],
        None if input_is_held(&train.u) => vec![Intersample::Zoh],
        None => Intersample::ALL.to_vec(),
    }
}

/// Fit the `linear` nominal: orders 1..=6 fitted on the first 75 % of `train`, the one with the
/// lowest free-run validation error on the rest (the lowest order within 2 % of it) refitted on
/// all of `train`. Under a zero-order hold the input enters one sample late; linear or smooth
/// between samples it enters at once with one tap more (`intersample`: the kinds tried, see
/// [`intersample_candidates`]). Returns the model, the chosen order and how the input was read.
pub fn fit_linear(
    train: &Record,
    scales: &Scales,
    intersample: &[Intersample],
) -> Result<(Model, usize, Intersample), NominalError> {
    let cut = ((1.0 - VALIDATION_FRACTION) * train.len() as f64) as usize;
    let (est, val) = (train.slice(0..cut), train.slice(cut..train.len()));
    let held = intersample.contains(&Intersample::Zoh);
    let smooth = intersample.iter().any(|&i| i != Intersample::Zoh);
    let kinds: Vec<Intersample> = [
        held.then_some(Intersample::Zoh),
        smooth.then_some(Intersample::Foh),
    ]
    .into_iter()
    .flatten()
    .collect();
    let scores: Vec<(usize, Intersample, f64)> = (1..=MAX_LINEAR_ORDER)
        .flat_map(|n| kinds.iter().map(move |&k| (n, k)))
        .map(|(n, k)| {
            let v = fit(&linear_structure(n, k), &est, scales, NOMINAL_PASSES)
                .map_or(f64::INFINITY, |f| f.model.rms_error(&val));
            (n, k, v)
        })
        .collect();
    let best = scores.iter().map(|s| s.2).fold(f64::INFINITY, f64::min);
    if !best.is_finite() {
        return Err(NominalError::NoFit(train.name.clone()));
    }
    let (order, kind) = scores
        .iter()
        .find(|s| s.2 <= best * (1.0 + ORDER_TOLERANCE))
        .map_or((1, Intersample::Zoh), |s| (s.0, s.1));
    let model = fit(
        &linear_structure(order, kind),
        train,
        scales,
        NOMINAL_PASSES,
    )
    .filter(|f| f.train_rms.is_finite())
    .map(|f| f.model)
    .ok_or_else(|| NominalError::NoFit(train.name.clone()))?;
    Ok((model, order, kind))
}

/// The linear structure of order `n` for an input read as `intersample`: one sample late under
/// a hold, at once with a tap more otherwise.
fn linear_structure(n: usize, intersample: Intersample) -> Structure {
    match intersample {
        Intersample::Zoh => Structure::linear(n, n, 1),
        _ => Structure::linear(n, n + 1, 0),
    }
}

/// The linear model of order `order` (delay one sample, a constant term) fitted on `train`.
pub fn fit_linear_of_order(
    train: &Record,
    scales: &Scales,
    order: usize,
) -> Result<Model, NominalError> {
    fit(
        &Structure::linear(order, order, 1),
        train,
        scales,
        NOMINAL_PASSES,
    )
    .filter(|f| f.train_rms.is_finite())
    .map(|f| f.model)
    .ok_or_else(|| NominalError::NoFit(train.name.clone()))
}
