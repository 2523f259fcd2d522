//! The one model family every nominal and every augmentation lives in, its least-squares fit and
//! its free-run simulation.
//!
//! ```text
//! ŷ_k = out( Σ_i a_i ŷ_{k-i} + Σ_j b_j v_{k-d-j} + Σ_l c_l f_{k-l} + Σ_m e_m ψ_{m,k} + bias )
//! ```
//! `v = in(u)` is the input after an input effect (saturation, dead zone, backlash, lag,
//! quantization), `f` are features of the output history (cubic stiffness, friction, play
//! operators, polynomial NARX terms), `ψ` are extra input-history or time signals (input-side
//! hysteresis, creep, drift) and `out` an output clip (overflow). Given the effect's few
//! continuous parameters, every coefficient enters linearly: one least-squares solve fits them,
//! then passes of Steiglitz–McBride (every signal filtered by the last denominator) and
//! pseudo-linear regression (regressors from the last free run) refine them
//! towards the output-error fit the judgement is made in.

use super::data::Record;
use nalgebra::{DMatrix, DVector};

/// Scales of the training data that make features dimensionless.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scales {
    /// Mean of y.
    pub y_center: f64,
    /// Standard deviation of y (> 0).
    pub y_scale: f64,
    /// Standard deviation of the per-sample change of y (> 0).
    pub dy_scale: f64,
    /// Mean of u.
    pub u_center: f64,
    /// Standard deviation of u (> 0).
    pub u_scale: f64,
    /// Standard deviation of the per-sample change of u (> 0).
    pub du_scale: f64,
    /// Time of the first training sample, s.
    pub t0_s: f64,
    /// Duration of the training part, s.
    pub span_s: f64,
}

fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len().max(1) as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n;
    (m, v.sqrt().max(1e-300))
}

fn diff(x: &[f64]) -> Vec<f64> {
    x.windows(2).map(|w| w[1] - w[0]).collect()
}

impl Scales {
    /// The scales of `train`.
    pub fn of(train: &Record) -> Scales {
        let (y_center, y_scale) = mean_std(&train.y);
        let (u_center, u_scale) = mean_std(&train.u);
        Scales {
            y_center,
            y_scale,
            dy_scale: mean_std(&diff(&train.y)).1,
            u_center,
            u_scale,
            du_scale: mean_std(&diff(&train.u)).1,
            t0_s: train.t0_s,
            span_s: (train.len() as f64 * train.dt_s).max(train.dt_s),
        }
    }
}

/// How the input reaches the linear dynamics (physical units of u).
#[derive(Debug, Clone, PartialEq)]
pub enum InputMap {
    /// v = u.
    Identity,
    /// v = clamp(u, lo, hi).
    Saturation {
        /// Lower limit.
        lo: f64,
        /// Upper limit.
        hi: f64,
    },
    /// v = 0 within `width` of `center`, else u shifted towards it by `width`.
    DeadZone {
        /// Centre of the dead band.
        center: f64,
        /// Half-width of the dead band.
        width: f64,
    },
    /// Play operator of half-width `width` (mechanical backlash).
    Backlash {
        /// Half-width of the play.
        width: f64,
    },
    /// First-order lag v_k = pole·v_{k-1} + (1 − pole)·u_k.
    Lag {
        /// Discrete pole, 0 ≤ pole < 1.
        pole: f64,
    },
    /// A lightly damped mode of unit static gain, v_k = a1·v_{k−1} + a2·v_{k−2} + (1 − a1 − a2)·u_k
    /// (on the input side of linear dynamics it is the same as on the output side).
    Mode {
        /// First recursion coefficient.
        a1: f64,
        /// Second recursion coefficient.
        a2: f64,
    },
    /// v = step·round(u/step).
    Quantization {
        /// Quantization step.
        step: f64,
    },
}

/// Play (backlash) operator step: the output follows the input once it leaves ±`r` around it.
pub fn play(state: f64, x: f64, r: f64) -> f64 {
    state.clamp(x - r, x + r)
}

impl InputMap {
    /// The transformed input.
    pub fn apply(&self, u: &[f64]) -> Vec<f64> {
        match *self {
            InputMap::Identity => u.to_vec(),
            InputMap::Saturation { lo, hi } => u.iter().map(|&x| x.clamp(lo, hi)).collect(),
            InputMap::DeadZone { center, width } => u
                .iter()
                .map(|&x| {
                    let d = x - center;
                    d.signum() * (d.abs() - width).max(0.0)
                })
                .collect(),
            InputMap::Backlash { width } => scan(u, |s, x| play(s, x, width)),
            InputMap::Lag { pole } => scan(u, |s, x| pole * s + (1.0 - pole) * x),
            InputMap::Mode { a1, a2 } => {
                let gain = 1.0 - a1 - a2;
                // At rest at the first input.
                let rest = u.first().copied().unwrap_or(0.0);
                let (mut v1, mut v2) = (rest, rest);
                u.iter()
                    .map(|&x| {
                        let v = a1 * v1 + a2 * v2 + gain * x;
                        (v2, v1) = (v1, v);
                        v
                    })
                    .collect()
            }
            InputMap::Quantization { step } => {
                u.iter().map(|&x| step * (x / step).round()).collect()
            }
        }
    }
}

/// Run a first-order recursion `s_k = f(s_{k-1}, x_k)` from `s = x_0`.
fn scan(x: &[f64], f: impl FnMut(f64, f64) -> f64) -> Vec<f64> {
    scan_from(x, None, f)
}

/// [`scan`] from the state `start` (`None`: the first sample).
fn scan_from(x: &[f64], start: Option<f64>, mut f: impl FnMut(f64, f64) -> f64) -> Vec<f64> {
    let mut s = start.or(x.first().copied()).unwrap_or(0.0);
    x.iter()
        .map(|&v| {
            s = f(s, v);
            s
        })
        .collect()
}

/// Extra regressor signals computed from the input and time alone.
#[derive(Debug, Clone, PartialEq)]
pub enum Exogenous {
    /// Prandtl–Ishlinskii bank: play operators of the scaled input with thresholds
    /// (units of the input's standard deviation), widened by `rate_gain`·|Δu|/σ(Δu).
    PlayBank {
        /// Thresholds, scaled units.
        thresholds: Vec<f64>,
        /// Rate dependence of the thresholds (0: rate independent).
        rate_gain: f64,
        /// Each play's departure from the input (bounded by its threshold) instead of the play:
        /// the loop without a gain of its own, which a kept nominal's gain change cannot hide in.
        relative: bool,
    },
    /// Slow first-order memory of the input (creep): the mean of unit-gain first-order filters
    /// s_k = pole·s_{k-1} + (1 − pole)·u_k, one per pole (one element, or one a decade of time
    /// constant for the logarithmic creep law).
    SlowFilter {
        /// Discrete poles, close to 1.
        poles: Vec<f64>,
        /// Whether the filters start at rest at zero drive (a machine switched on at the
        /// record's start) rather than settled at the first input.
        from_rest: bool,
    },
    /// Linear trend in time over the training span (drift).
    Trend,
}

impl Exogenous {
    fn width(&self) -> usize {
        match self {
            Exogenous::PlayBank { thresholds, .. } => thresholds.len(),
            Exogenous::SlowFilter { .. } | Exogenous::Trend => 1,
        }
    }

    /// Whether the signals enter through the input taps (input-derived) or directly (time).
    fn tapped(&self) -> bool {
        !matches!(self, Exogenous::Trend)
    }

    /// Its signals over `rec` (one vector per signal).
    fn series(&self, rec: &Record, u: &[f64], s: &Scales) -> Vec<Vec<f64>> {
        let scaled: Vec<f64> = u.iter().map(|x| (x - s.u_center) / s.u_scale).collect();
        match self {
            Exogenous::PlayBank {
                thresholds,
                rate_gain,
                relative,
            } => thresholds
                .iter()
                .map(|&r| {
                    let mut prev = scaled.first().copied().unwrap_or(0.0);
                    let plays = scan(&scaled, |st, x| {
                        let rate = (x - prev).abs() * s.u_scale / s.du_scale;
                        prev = x;
                        play(st, x, r * (1.0 + rate_gain * rate))
                    });
                    if *relative {
                        plays.iter().zip(&scaled).map(|(p, x)| p - x).collect()
                    } else {
                        plays
                    }
                })
                .collect(),
            Exogenous::SlowFilter { poles, from_rest } => {
                let weight = 1.0 / poles.len() as f64;
                let mut sum = vec![0.0; scaled.len()];
                let rest = -s.u_center / s.u_scale;
                for pole in poles {
                    let element = scan_from(&scaled, from_rest.then_some(rest), |st, x| {
                        pole * st + (1.0 - pole) * x
                    });
                    for (a, e) in sum.iter_mut().zip(element) {
                        *a += weight * e;
                    }
                }
                vec![sum]
            }
            Exogenous::Trend => vec![(0..rec.len())
                .map(|k| (rec.t0_s + k as f64 * rec.dt_s - s.t0_s) / s.span_s)
                .collect()],
        }
    }
}

/// Features of the output history, entering at lags 1..=`lags`.
#[derive(Debug, Clone, PartialEq)]
pub enum Feedback {
    /// Cubic stiffness: ((y − y₀)/σ_y)³ about the spring's rest position y₀ (the record's
    /// centre ȳ, or 0 for a unipolar stroke that starts from rest).
    Cubic {
        /// Rest position y₀, unit of y.
        origin: f64,
    },
    /// Coulomb friction: smooth sign of the output (a velocity) or of its rate (a position).
    Sign {
        /// Use the output's per-sample change instead of the output.
        rate: bool,
        /// Width of the smooth sign (tanh(x/width)), scaled units.
        width: f64,
    },
    /// Stribeck friction: sign and sign·exp(−(x/vs)²) of the output or its rate.
    Stribeck {
        /// Use the output's per-sample change.
        rate: bool,
        /// Width of the smooth sign, scaled units.
        width: f64,
        /// Stribeck velocity, scaled units.
        vs: f64,
    },
    /// Prandtl–Ishlinskii bank on the scaled, centred output (hysteresis in the feedback path).
    PlayBank {
        /// Thresholds, units of σ_y.
        thresholds: Vec<f64>,
        /// Each play's departure from the output instead of the play (see the input bank's).
        relative: bool,
    },
    /// All monomials of degree 2 and 3 in (y_k, y_{k-1}, v_k), scaled: a generic NARX.
    Polynomial,
}

/// Sign smoothed over `width` (a measured velocity is never exactly zero at a reversal).
fn smooth_sign(x: f64, width: f64) -> f64 {
    (x / width).tanh()
}

/// Sequential state of a feedback feature.
#[derive(Debug, Clone)]
struct FeedbackState {
    plays: Vec<f64>,
    started: bool,
}

impl Feedback {
    fn width(&self) -> usize {
        match self {
            Feedback::Cubic { .. } | Feedback::Sign { .. } => 1,
            Feedback::Stribeck { .. } => 2,
            Feedback::PlayBank { thresholds, .. } => thresholds.len(),
            Feedback::Polynomial => 16,
        }
    }

    fn state(&self) -> FeedbackState {
        FeedbackState {
            plays: vec![0.0; self.width()],
            started: false,
        }
    }

    /// Features of time k from y_k, y_{k-1} and v_k, appended to `out`.
    fn step(
        &self,
        st: &mut FeedbackState,
        y: f64,
        y_prev: f64,
        v: f64,
        s: &Scales,
        out: &mut Vec<f64>,
    ) {
        let yc = (y - s.y_center) / s.y_scale;
        let motion = |rate: bool| {
            if rate {
                (y - y_prev) / s.dy_scale
            } else {
                y / s.y_scale
            }
        };
        match self {
            Feedback::Cubic { origin } => out.push(((y - origin) / s.y_scale).powi(3)),
            Feedback::Sign { rate, width } => out.push(smooth_sign(motion(*rate), *width)),
            Feedback::Stribeck { rate, width, vs } => {
                let x = motion(*rate);
                let sg = smooth_sign(x, *width);
                out.push(sg);
                out.push(sg * (-(x / vs) * (x / vs)).exp());
            }
            Feedback::PlayBank {
                thresholds,
                relative,
            } => {
                if !st.started {
                    st.plays.iter_mut().for_each(|p| *p = yc);
                }
                let base = if *relative { yc } else { 0.0 };
                for (p, &r) in st.plays.iter_mut().zip(thresholds) {
                    *p = play(*p, yc, r);
                    out.push(*p - base);
                }
            }
            Feedback::Polynomial => {
                let z = [
                    yc,
                    (y_prev - s.y_center) / s.y_scale,
                    (v - s.u_center) / s.u_scale,
                ];
                for i in 0..3 {
                    for j in i..3 {
                        out.push(z[i] * z[j]);
                        for zk in &z[j..] {
                            out.push(z[i] * z[j] * zk);
                        }
                    }
                }
            }
        }
        st.started = true;
    }
}

/// The output map: a clip (a tank that overflows, an amplifier at its rail) or the sensor's
/// resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutputMap {
    /// ŷ as computed.
    Identity,
    /// ŷ clamped to [lo, hi]; the clamped value is the state that feeds back.
    Clip {
        /// Lower limit, unit of y.
        lo: f64,
        /// Upper limit, unit of y.
        hi: f64,
    },
    /// The sensor reads ŷ rounded to the lattice `offset + k·step`; the unrounded value is the
    /// state that feeds back (the machine moves smoothly, only its reading is coarse).
    ///
    /// A coarser stage before the reading (a reduced-resolution converter or channel) first
    /// rounds ŷ to its own lattice.
    Quantize {
        /// Resolution of the reading, unit of y.
        step: f64,
        /// A point of the reading's lattice, unit of y.
        offset: f64,
        /// The coarser stage's lattice (step, a point on it), unit of y.
        coarse: Option<(f64, f64)>,
    },
}

/// The structure of a model: orders, delay and effect terms.
#[derive(Debug, Clone, PartialEq)]
pub struct Structure {
    /// Output lags (poles).
    pub na: usize,
    /// Input taps.
    pub nb: usize,
    /// Input delay in samples (1 for a strictly proper sampled system).
    pub delay: usize,
    /// Input effect.
    pub input: InputMap,
    /// Extra input/time signals.
    pub exogenous: Vec<Exogenous>,
    /// Output-history features and the number of their lags.
    pub feedback: Option<(Feedback, usize)>,
    /// Output clip.
    pub output: OutputMap,
    /// Constant term (an offset the nominal may lack).
    pub bias: bool,
    /// A kept nominal's input taps (`None`: the coefficients are all fitted). The input-derived
    /// extra signals pass through them, one coefficient each, so that the effect reaches the
    /// output the way the input does (else each signal has its own `nb` taps); and free runs
    /// start from the initial state fitted to the record's first samples (see
    /// [`Model::simulate`]), since kept coefficients cannot absorb a start off the machine's
    /// state the way refitted ones do.
    pub kept_taps: Option<Vec<f64>>,
}

impl Structure {
    /// A linear structure of order `n` with delay `delay` and a constant term.
    pub fn linear(na: usize, nb: usize, delay: usize) -> Structure {
        Structure {
            na,
            nb,
            delay,
            input: InputMap::Identity,
            exogenous: Vec::new(),
            feedback: None,
            output: OutputMap::Identity,
            bias: true,
            kept_taps: None,
        }
    }

    /// Number of linear coefficients.
    pub fn n_coefficients(&self) -> usize {
        self.na
            + self.nb
            + self.feedback.as_ref().map_or(0, |(f, l)| f.width() * l)
            + self
                .exogenous
                .iter()
                .map(|e| {
                    e.width()
                        * if e.tapped() {
                            self.taps_per_signal()
                        } else {
                            1
                        }
                })
                .sum::<usize>()
            + usize::from(self.bias)
    }

    /// Coefficients of each input-derived extra signal: one through kept taps, else `nb`.
    fn taps_per_signal(&self) -> usize {
        if self.kept_taps.is_some() {
            1
        } else {
            self.nb
        }
    }

    /// First sample index whose regressors are all defined.
    fn start(&self) -> usize {
        let fb = self.feedback.as_ref().map_or(0, |(_, l)| *l);
        self.na.max(self.delay + self.nb.max(1) - 1).max(fb).max(1)
    }
}

/// Signals a record gives the regression once the structure is known.
struct Signals {
    v: Vec<f64>,
    /// Extra signals and whether each enters through the input taps.
    exo: Vec<(bool, Vec<f64>)>,
    /// The constant regressor (ones, or ones filtered like the rest).
    constant: Vec<f64>,
}

/// Filter the `stride` interleaved channels of `x` in place by 1/A(q⁻¹), `a[0] = 1`.
fn inverse_filter(a: &[f64], x: &mut [f64], stride: usize) {
    for k in 0..x.len() {
        let lag_max = (k / stride).min(a.len() - 1);
        let mut acc = x[k];
        for (i, ai) in a.iter().enumerate().take(lag_max + 1).skip(1) {
            acc -= ai * x[k - i * stride];
        }
        x[k] = acc;
    }
}

/// Output-history features of the structure, kept while y is produced sample by sample.
struct FeatureTrack<'a> {
    def: Option<(&'a Feedback, usize)>,
    state: Option<FeedbackState>,
    /// `values[k]`: the features of time k, flattened.
    values: Vec<f64>,
    width: usize,
    scratch: Vec<f64>,
}

impl<'a> FeatureTrack<'a> {
    fn new(structure: &'a Structure, n: usize) -> Self {
        let def = structure.feedback.as_ref().map(|(f, l)| (f, *l));
        let width = def.map_or(0, |(f, _)| f.width());
        Self {
            state: def.map(|(f, _)| f.state()),
            def,
            values: Vec::with_capacity(width * n),
            width,
            scratch: Vec::with_capacity(width),
        }
    }

    fn push(&mut self, y: f64, y_prev: f64, v: f64, s: &Scales) {
        if let (Some((f, _)), Some(st)) = (self.def, self.state.as_mut()) {
            self.scratch.clear();
            f.step(st, y, y_prev, v, s, &mut self.scratch);
            self.values.extend_from_slice(&self.scratch);
        }
    }
}

/// A fitted (or given) model: structure, coefficients, scales.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Its structure.
    pub structure: Structure,
    /// Coefficients in regressor order: a, b, feedback features by lag, exogenous (by input tap
    /// when input-derived and the taps are not kept), bias.
    pub theta: Vec<f64>,
    /// Scales of the training data.
    pub scales: Scales,
}

/// A least-squares solution and what it says about its own uncertainty.
#[derive(Debug, Clone)]
pub struct LsFit {
    /// Coefficients.
    pub theta: Vec<f64>,
    /// Their standard deviations (from the residual variance and (XᵀX)⁻¹).
    pub std: Vec<f64>,
}

impl LsFit {
    /// The coefficients `kept` (standard deviation 0) followed by `free`, fitted on `rows` rows
    /// with residual sum of squares `rss` and (XᵀX)⁺ diagonal `cov_diag`.
    fn kept_and_free(
        kept: &[f64],
        free: Vec<f64>,
        cov_diag: &[f64],
        rss: f64,
        rows: usize,
    ) -> LsFit {
        let sigma2 = rss / rows.saturating_sub(free.len()).max(1) as f64;
        LsFit {
            theta: kept.iter().copied().chain(free).collect(),
            std: std::iter::repeat_n(0.0, kept.len())
                .chain(cov_diag.iter().map(|c| (sigma2 * c).sqrt()))
                .collect(),
        }
    }
}

impl Structure {
    fn signals(&self, rec: &Record, s: &Scales) -> Signals {
        let v = self.input.apply(&rec.u);
        let exo = self
            .exogenous
            .iter()
            .flat_map(|e| e.series(rec, &v, s).into_iter().map(|x| (e.tapped(), x)))
            .collect();
        let constant = if self.bias {
            vec![1.0; rec.len()]
        } else {
            Vec::new()
        };
        Signals { v, exo, constant }
    }

    /// Regressors of time k into `row`, from the output history `y[..k]` and features.
    fn row(&self, k: usize, y: &[f64], sig: &Signals, feats: &FeatureTrack, row: &mut Vec<f64>) {
        row.clear();
        for i in 1..=self.na {
            row.push(y[k - i]);
        }
        for j in 0..self.nb {
            row.push(sig.v[k - self.delay - j]);
        }
        if let Some((_, lags)) = feats.def {
            for l in 1..=lags {
                let at = (k - l) * feats.width;
                row.extend_from_slice(&feats.values[at..at + feats.width]);
            }
        }
        for (tapped, e) in &sig.exo {
            if *tapped {
                let tap = |j: usize| e[k - self.delay - j];
                match &self.kept_taps {
                    Some(taps) => row.push(taps.iter().enumerate().map(|(j, b)| b * tap(j)).sum()),
                    None => row.extend((0..self.nb).map(tap)),
                }
            } else {
                row.push(e[k]);
            }
        }
        if self.bias {
            row.push(sig.constant[k]);
        }
    }

    /// Least squares of `target` (the measured output, or a Gauss–Newton target) on the
    /// regressors of `rec`; with `prefilter` = A(q⁻¹) (leading 1) every signal is first filtered
    /// by 1/A (a Steiglitz–McBride pass towards the output-error fit). With `simulated`, the
    /// output lags and features come from that free run instead (a pseudo-linear regression
    /// pass; with both, the regressors are the output-error gradient). Rows before `from` are
    /// left out. The leading coefficients are held at `kept` (empty: every one is fitted; their
    /// standard deviations are then 0).
    #[allow(clippy::too_many_arguments)]
    fn least_squares(
        &self,
        rec: &Record,
        s: &Scales,
        target: &[f64],
        prefilter: Option<&[f64]>,
        simulated: Option<&[f64]>,
        from: usize,
        kept: &[f64],
    ) -> Option<LsFit> {
        let mut sig = self.signals(rec, s);
        let n = rec.len();
        let source = simulated.unwrap_or(&rec.y);
        let mut feats = FeatureTrack::new(self, n);
        for k in 0..n {
            feats.push(source[k], source[k.saturating_sub(1)], sig.v[k], s);
        }
        let mut target = target.to_vec();
        let mut lags = source.to_vec();
        if let Some(a) = prefilter {
            inverse_filter(a, &mut target, 1);
            inverse_filter(a, &mut lags, 1);
            inverse_filter(a, &mut sig.v, 1);
            for (_, e) in &mut sig.exo {
                inverse_filter(a, e, 1);
            }
            inverse_filter(a, &mut feats.values, feats.width.max(1));
            if target.iter().chain(&sig.v).any(|v| !v.is_finite()) {
                return None;
            }
        }
        if let Some(a) = prefilter {
            inverse_filter(a, &mut sig.constant, 1);
        }
        let history = &lags;
        let p = self.n_coefficients();
        let mut row = Vec::with_capacity(p);
        // Samples at the clip are explained by the clip, not by the dynamics.
        let used: Vec<usize> = (self.start().max(from)..n)
            .filter(|&k| match self.output {
                OutputMap::Clip { lo, hi } => {
                    // An open side (infinite) takes its margin from the output's spread.
                    let span = (hi - lo).abs();
                    let margin = 1e-3 * if span.is_finite() { span } else { s.y_scale };
                    rec.y[k] < hi - margin && rec.y[k] > lo + margin
                }
                OutputMap::Identity | OutputMap::Quantize { .. } => true,
            })
            .collect();
        let rows = used.len();
        let m = kept.len();
        if rows <= p || m > p {
            return None;
        }
        let mut x = DMatrix::<f64>::zeros(rows, p - m);
        let mut t = DVector::from_iterator(rows, used.iter().map(|&k| target[k]));
        for (r, &k) in used.iter().enumerate() {
            self.row(k, history, &sig, &feats, &mut row);
            t[r] -= row.iter().zip(kept).map(|(v, c)| v * c).sum::<f64>();
            for (i, v) in row.iter().enumerate().skip(m) {
                x[(r, i - m)] = *v;
            }
        }
        let (free, cov_diag, rss) = solve_scaled(x, &t)?;
        Some(LsFit::kept_and_free(kept, free, &cov_diag, rss, rows))
    }

    /// One Gauss–Newton step on the free-run (output-error) criterion from `theta`, whose free
    /// run over `rec` is `simulated`: the gradient of the free run is its regressors filtered by
    /// 1/A (A the denominator of `theta`; the features' own dependence on the run is left out),
    /// and the step's target `e + J·θ` is passed as `A·e + ŷ` through the same filter. Returns
    /// the full step's coefficients and their output-error standard deviations.
    fn gauss_newton(
        &self,
        rec: &Record,
        s: &Scales,
        theta: &[f64],
        simulated: &[f64],
    ) -> Option<LsFit> {
        let a = denominator(&theta[..self.na]);
        let e: Vec<f64> = rec.y.iter().zip(simulated).map(|(y, m)| y - m).collect();
        let target: Vec<f64> = (0..e.len())
            .map(|k| {
                let lagged: f64 = (1..a.len().min(k + 1)).map(|i| a[i] * e[k - i]).sum();
                e[k] + lagged + simulated[k]
            })
            .collect();
        self.least_squares(
            rec,
            s,
            &target,
            Some(&a),
            Some(simulated),
            burn_in(rec.len()),
            &[],
        )
    }

    /// One Gauss–Newton step on the free-run error of `theta` (free run `simulated` over `rec`)
    /// for its coefficients after the leading `kept`, which stay as they are: with the poles
    /// kept, the sensitivity of the run to each free coefficient is its regressor passed through
    /// the poles from the first simulated sample (exact for input-derived terms and the offset;
    /// the output features' own dependence on the run is left out).
    fn gauss_newton_kept(
        &self,
        rec: &Record,
        s: &Scales,
        theta: &[f64],
        simulated: &[f64],
        kept: usize,
    ) -> Option<LsFit> {
        let sig = self.signals(rec, s);
        let n = rec.len().min(simulated.len());
        let p = self.n_coefficients();
        if kept < self.na || kept >= p || theta.len() != p {
            return None;
        }
        let free = p - kept;
        let mut feats = FeatureTrack::new(self, n);
        for k in 0..n {
            feats.push(simulated[k], simulated[k.saturating_sub(1)], sig.v[k], s);
        }
        let start = self.start().min(n);
        let mut sensitivity = vec![0.0; n * free];
        let mut row = Vec::with_capacity(p);
        for k in start..n {
            self.row(k, simulated, &sig, &feats, &mut row);
            for j in 0..free {
                let carried: f64 = (1..=self.na.min(k - start))
                    .map(|i| theta[i - 1] * sensitivity[(k - i) * free + j])
                    .sum();
                sensitivity[k * free + j] = row[kept + j] + carried;
            }
        }
        let used: Vec<usize> = (burn_in(n).max(start)..n).collect();
        if used.len() <= free {
            return None;
        }
        let x = DMatrix::from_fn(used.len(), free, |r, j| sensitivity[used[r] * free + j]);
        let e = DVector::from_iterator(used.len(), used.iter().map(|&k| rec.y[k] - simulated[k]));
        let (step, cov_diag, rss) = solve_scaled(x, &e)?;
        let stepped = theta[kept..]
            .iter()
            .zip(&step)
            .map(|(t, d)| t + d)
            .collect();
        Some(LsFit::kept_and_free(
            &theta[..kept],
            stepped,
            &cov_diag,
            rss,
            used.len(),
        ))
    }
}

/// Sweeps the SVD of a triangle may take before it counts as failed.
const SVD_MAX_SWEEPS: usize = 1000;

/// The SVD of `r`, or `None` when it has a non-finite entry or does not converge (nalgebra's
/// unbounded iteration does not return on a NaN).
fn bounded_svd(r: DMatrix<f64>) -> Option<nalgebra::SVD<f64, nalgebra::Dyn, nalgebra::Dyn>> {
    if r.iter().any(|v| !v.is_finite()) {
        return None;
    }
    r.try_svd(true, true, f64::EPSILON, SVD_MAX_SWEEPS)
}

/// Singular values of the column-scaled regressors below this share of the largest are dropped
/// (directions the data do not determine are left at zero instead of fitted to rounding).
const RELATIVE_RANK_TOLERANCE: f64 = 1e-11;

/// Least squares `x·θ ≈ t` by QR of the column-scaled `x` and an SVD of its triangle (the
/// regressors of a finely sampled record are nearly collinear: the normal equations would square
/// their condition). Returns θ, the diagonal of (XᵀX)⁺ and the residual sum of squares.
fn solve_scaled(mut x: DMatrix<f64>, t: &DVector<f64>) -> Option<(Vec<f64>, Vec<f64>, f64)> {
    let p = x.ncols();
    let d: Vec<f64> = (0..p).map(|i| x.column(i).norm().max(1e-300)).collect();
    for (i, di) in d.iter().enumerate() {
        x.column_mut(i).unscale_mut(*di);
    }
    let qr = x.clone().qr();
    let mut qt = t.clone();
    qr.q_tr_mul(&mut qt);
    let svd = bounded_svd(qr.r())?;
    let (u, v_t) = (svd.u?, svd.v_t?);
    let largest = svd.singular_values.max();
    let rhs = u.transpose() * qt.rows(0, p);
    let mut z = DVector::<f64>::zeros(p);
    let mut cov = vec![0.0; p];
    for (j, &sv) in svd.singular_values.iter().enumerate() {
        if sv <= RELATIVE_RANK_TOLERANCE * largest {
            continue;
        }
        let vj = v_t.row(j).transpose();
        z += &vj * (rhs[j] / sv);
        for (c, vij) in cov.iter_mut().zip(vj.iter()) {
            *c += vij * vij / (sv * sv);
        }
    }
    let rss = (t - &x * &z).norm_squared();
    let theta: Vec<f64> = z.iter().zip(&d).map(|(z, d)| z / d).collect();
    if theta.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let cov = cov.iter().zip(&d).map(|(c, d)| c / (d * d)).collect();
    Some((theta, cov, rss))
}

/// A(q⁻¹) = 1 − Σ aᵢ q⁻ⁱ of the output recursion `ŷ_k = Σ aᵢ ŷ_{k−i} + …` (leading 1).
fn denominator(a: &[f64]) -> Vec<f64> {
    std::iter::once(1.0).chain(a.iter().map(|t| -t)).collect()
}

/// Largest |ŷ − ȳ| a free run may reach, in training standard deviations, before it counts as
/// diverged.
const DIVERGED_SCALES: f64 = 1e3;

impl Model {
    /// Free-run simulation over `rec` from the straight line that fits the measured output's
    /// first samples, or, with [`Structure::kept_taps`], from the initial state that best
    /// fits the record's first [`burn_in`] samples (see [`Model::initial_state`]). `None` when
    /// the run diverges.
    pub fn simulate(&self, rec: &Record) -> Option<Vec<f64>> {
        let st = &self.structure;
        let sig = st.signals(rec, &self.scales);
        let start = st.start().min(rec.len());
        let mut initial = initial_condition(&rec.y[..start]);
        let mut first = self.run(rec, &sig, &initial)?;
        let correction = if st.kept_taps.is_some() {
            self.initial_state(rec, &first, start)
        } else {
            None
        };
        let Some(correction) = correction else {
            return Some(self.read(first, start));
        };
        if st.feedback.is_none() && !matches!(st.output, OutputMap::Clip { .. }) {
            // Linear in its initial values: the corrected run is the first one plus the poles'
            // free response to the correction.
            let h = free_response(&self.theta[..st.na], &correction, start, first.len());
            for (y, d) in first.iter_mut().zip(&h) {
                *y += d;
            }
            return Some(self.read(first, start));
        }
        for (y, c) in initial[start - st.na..].iter_mut().zip(correction) {
            *y += c;
        }
        let run = self.run(rec, &sig, &initial).unwrap_or(first);
        Some(self.read(run, start))
    }

    /// The correction of the last `na` initial values that best fits, by least squares, the
    /// free run `run` (from the straight-line start) to the measured output over the record's
    /// first [`burn_in`] samples: the poles' free response to each initial value is the basis.
    /// A straight line through a few noisy samples starts the slow modes of a finely sampled
    /// model off the machine's state, and their transient outlasts the burn-in; an initial
    /// state estimated from the data is the output-error practice. `None` when there is too
    /// little record for it.
    fn initial_state(&self, rec: &Record, run: &[f64], start: usize) -> Option<Vec<f64>> {
        let na = self.structure.na;
        let window = burn_in(rec.len()).min(run.len());
        if na == 0 || start < na || window <= start + 2 * na {
            return None;
        }
        let rows = window - start;
        let mut basis = DMatrix::<f64>::zeros(rows, na);
        for i in 0..na {
            // Free response to a unit change of initial value `start − na + i`.
            let mut unit = vec![0.0; na];
            unit[i] = 1.0;
            let h = free_response(&self.theta[..na], &unit, start, window);
            basis.column_mut(i).copy_from_slice(&h[start..]);
        }
        let e = DVector::from_iterator(rows, (start..window).map(|k| rec.y[k] - run[k]));
        let (correction, _, _) = solve_scaled(basis, &e)?;
        Some(correction)
    }

    /// Free run over `rec` whose output state at sample `at` (its last `na` values) is
    /// corrected by least squares so that the run fits the measured `rec.y[at..]`: the state
    /// the run is judged from, estimated from the data it is judged on, as MATLAB's `compare`
    /// does by default. The poles' free response to each of those values is the basis; with
    /// output-history features the correction passes through the linear part only. `None` when
    /// the run diverges.
    pub fn simulate_estimating_state(&self, rec: &Record, at: usize) -> Option<Vec<f64>> {
        let st = &self.structure;
        let sig = st.signals(rec, &self.scales);
        let start = st.start().min(rec.len());
        let initial = initial_condition(&rec.y[..start]);
        let mut run = self.run(rec, &sig, &initial)?;
        let (na, n) = (st.na, run.len());
        let at = at.max(start);
        if na > 0 && n > at + 2 * na {
            let rows = n - at;
            let mut basis = DMatrix::<f64>::zeros(rows, na);
            let mut responses = Vec::with_capacity(na);
            for i in 0..na {
                let mut unit = vec![0.0; na];
                unit[i] = 1.0;
                let h = free_response(&self.theta[..na], &unit, at, n);
                basis.column_mut(i).copy_from_slice(&h[at..]);
                responses.push(h);
            }
            let e = DVector::from_iterator(rows, (at..n).map(|k| rec.y[k] - run[k]));
            if let Some((correction, _, _)) = solve_scaled(basis, &e) {
                for (c, h) in correction.iter().zip(&responses) {
                    for k in at..n {
                        run[k] += c * h[k];
                    }
                }
            }
        }
        Some(self.read(run, start))
    }

    /// Free run over `rec` from rest: the output's initial values at the linear part's
    /// equilibrium for the record's first (transformed) input. `None` when the run diverges.
    pub fn simulate_from_rest(&self, rec: &Record) -> Option<Vec<f64>> {
        let st = &self.structure;
        let sig = st.signals(rec, &self.scales);
        let start = st.start().min(rec.len());
        let (na, nb) = (st.na, st.nb);
        let a_sum: f64 = self.theta[..na].iter().sum();
        let b_sum: f64 = self.theta[na..na + nb].iter().sum();
        let bias = if st.bias {
            self.theta.last().copied().unwrap_or(0.0)
        } else {
            0.0
        };
        let v0 = sig.v.first().copied().unwrap_or(0.0);
        let rest = if (1.0 - a_sum).abs() > 1e-9 {
            (b_sum * v0 + bias) / (1.0 - a_sum)
        } else {
            rec.y.first().copied().unwrap_or(0.0)
        };
        let run = self.run(rec, &sig, &vec![rest; start])?;
        Some(self.read(run, start))
    }

    /// The free run over the signals `sig` of `rec` from the initial values `initial` (the
    /// state that feeds back: unrounded), or `None` when it diverges.
    fn run(&self, rec: &Record, sig: &Signals, initial: &[f64]) -> Option<Vec<f64>> {
        let st = &self.structure;
        let s = &self.scales;
        let n = rec.len();
        let start = initial.len();
        let mut y = initial.to_vec();
        y.reserve(n - start);
        let mut feats = FeatureTrack::new(st, n);
        for k in 0..start {
            feats.push(y[k], y[k.saturating_sub(1)], sig.v[k], s);
        }
        let mut row = Vec::with_capacity(self.theta.len());
        let limit = DIVERGED_SCALES * s.y_scale;
        for k in start..n {
            st.row(k, &y, sig, &feats, &mut row);
            let mut yk: f64 = row.iter().zip(&self.theta).map(|(r, t)| r * t).sum();
            if let OutputMap::Clip { lo, hi } = st.output {
                yk = yk.clamp(lo, hi);
            }
            if !yk.is_finite() || (yk - s.y_center).abs() > limit {
                return None;
            }
            y.push(yk);
            feats.push(yk, y[k - 1], sig.v[k], s);
        }
        Some(y)
    }

    /// What the sensor reads of the run `y` (rounded to its lattice after `start`, when the
    /// output map quantizes).
    fn read(&self, mut y: Vec<f64>, start: usize) -> Vec<f64> {
        if let OutputMap::Quantize {
            step,
            offset,
            coarse,
        } = self.structure.output
        {
            let round =
                |v: f64, (step, offset): (f64, f64)| offset + step * ((v - offset) / step).round();
            for v in &mut y[start..] {
                let staged = coarse.map_or(*v, |stage| round(*v, stage));
                *v = round(staged, (step, offset));
            }
        }
        y
    }

    /// Free-run RMS error over `rec` once the initial condition's transient is over (after
    /// [`burn_in`] samples; ∞ when the run diverges).
    pub fn rms_error(&self, rec: &Record) -> f64 {
        self.simulate(rec)
            .map_or(f64::INFINITY, |sim| settled_rms(&sim, &rec.y))
    }
}

/// The free response over `len` samples of the output recursion `ŷ_k = Σ aᵢ ŷ_{k−i}` whose last
/// `a.len()` initial values, just before `start`, are `initial` (zero before them).
fn free_response(a: &[f64], initial: &[f64], start: usize, len: usize) -> Vec<f64> {
    let na = a.len();
    let mut h = vec![0.0; len];
    h[start - na..start].copy_from_slice(initial);
    for k in start..len {
        h[k] = (1..=na).map(|j| a[j - 1] * h[k - j]).sum();
    }
    h
}

/// The straight line that fits `y` (least squares), at its samples: the free run's initial
/// condition. Beyond two lags the measured samples themselves would not do: their rounding and
/// noise, differenced by the model's recursion, start a finely sampled model with a large
/// spurious transient (a smooth initial condition is off by the motion's curvature only).
fn initial_condition(y: &[f64]) -> Vec<f64> {
    let n = y.len();
    if n <= 2 {
        return y.to_vec();
    }
    let tm = (n - 1) as f64 / 2.0;
    let ym = y.iter().sum::<f64>() / n as f64;
    let (sxy, sxx) = y.iter().enumerate().fold((0.0, 0.0), |(a, b), (k, v)| {
        let t = k as f64 - tm;
        (a + t * (v - ym), b + t * t)
    });
    let slope = sxy / sxx;
    (0..n).map(|k| ym + slope * (k as f64 - tm)).collect()
}

/// Share of a record at its start whose free-run error a fit does not count: the transient of
/// an initial condition read from a few noisy samples, which would otherwise favour dynamics
/// that hide it over the machine's own.
const BURN_IN_FRACTION: f64 = 0.05;

/// Samples at the start of a record of `n` whose free-run error a fit does not count.
pub fn burn_in(n: usize) -> usize {
    (BURN_IN_FRACTION * n as f64) as usize
}

/// RMS of a − b after the first [`burn_in`] samples.
fn settled_rms(a: &[f64], b: &[f64]) -> f64 {
    let from = burn_in(a.len().min(b.len()));
    rms_diff(&a[from..], &b[from..])
}

/// RMS of a − b.
pub fn rms_diff(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()).max(1) as f64;
    (a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>() / n).sqrt()
}

/// A fit and its free-run training error.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// The model.
    pub model: Model,
    /// Coefficient standard deviations.
    pub std: Vec<f64>,
    /// Free-run RMS error on the training part (after its [`burn_in`]).
    pub train_rms: f64,
}

/// Refinement passes of a final fit.
pub const REFINE_PASSES: usize = 4;

/// Fit `structure` on `train`: equation-error least squares, then `passes` refinement passes; the
/// pass with the lowest free-run
/// training error is kept.
pub fn fit(
    structure: &Structure,
    train: &Record,
    scales: &Scales,
    passes: usize,
) -> Option<Fitted> {
    fit_from(structure, train, scales, passes, None, &[])
}

/// [`fit`], its first Steiglitz–McBride pass filtered by the poles `start` (output recursion
/// coefficients `a_i`, e.g. a nominal's) instead of the equation-error fit's: the equation-error
/// fit of finely sampled, lightly damped dynamics read through a coarse sensor is far from the
/// output-error one, and the passes from it may not get there. The leading coefficients are held
/// at `kept` throughout (empty: all are fitted).
pub fn fit_from(
    structure: &Structure,
    train: &Record,
    scales: &Scales,
    passes: usize,
    start: Option<&[f64]>,
    kept: &[f64],
) -> Option<Fitted> {
    let ls = structure.least_squares(train, scales, &train.y, None, None, 0, kept)?;
    let mut best = Fitted {
        model: Model {
            structure: structure.clone(),
            theta: ls.theta,
            scales: *scales,
        },
        std: ls.std,
        train_rms: f64::INFINITY,
    };
    best.train_rms = best.model.rms_error(train);
    // Each pass tries a Steiglitz–McBride step (filtered by the last denominator) and a
    // pseudo-linear step (regressors from the last free run); the best model seen is kept.
    let mut theta = best.model.theta.clone();
    let mut sim = best.model.simulate(train);
    for pass in 0..passes {
        let a = match start {
            Some(poles) if pass == 0 => denominator(poles),
            _ => denominator(&theta[..structure.na]),
        };
        let steps = [
            structure.least_squares(train, scales, &train.y, Some(&a), None, 0, kept),
            sim.as_deref().and_then(|h| {
                structure.least_squares(train, scales, &train.y, None, Some(h), 0, kept)
            }),
        ];
        let mut pass_best: Option<(Fitted, Option<Vec<f64>>)> = None;
        for ls in steps.into_iter().flatten() {
            let model = Model {
                structure: structure.clone(),
                theta: ls.theta,
                scales: *scales,
            };
            let run = model.simulate(train);
            let train_rms = run
                .as_ref()
                .map_or(f64::INFINITY, |r| settled_rms(r, &train.y));
            if pass_best.as_ref().is_none_or(|b| train_rms < b.0.train_rms) {
                let fitted = Fitted {
                    model,
                    std: ls.std,
                    train_rms,
                };
                pass_best = Some((fitted, run));
            }
        }
        let Some((fitted, run)) = pass_best else {
            break;
        };
        theta = fitted.model.theta.clone();
        sim = run;
        if fitted.train_rms < best.train_rms {
            best = fitted;
        }
    }
    refine_output_error(&mut best, train, gauss_newton_steps(passes), kept.len());
    Some(best)
}

/// The output-error refinement of a fit with `passes` passes, started at `model` itself (no
/// passes before it): e.g. a linear model started at the linear part of a richer fit. `None`
/// when `model` does not run on `train`.
pub fn refine_from(model: Model, train: &Record, passes: usize) -> Option<Fitted> {
    let train_rms = settled_rms(&model.simulate(train)?, &train.y);
    let mut fitted = Fitted {
        std: vec![0.0; model.theta.len()],
        model,
        train_rms,
    };
    refine_output_error(&mut fitted, train, gauss_newton_steps(passes), 0);
    Some(fitted)
}

/// The Gauss–Newton covariance σ²·(JᵀJ)⁻¹ of parameters whose free run `run` (against `y`) has
/// the forward-difference `jacobian` (samples × parameters), σ² the residual variance; infinite
/// when JᵀJ is singular (a parameter the record cannot see has no finite spread).
pub fn gauss_newton_covariance(jacobian: &DMatrix<f64>, run: &[f64], y: &[f64]) -> DMatrix<f64> {
    let (n, p) = jacobian.shape();
    let sse: f64 = run.iter().zip(y).map(|(s, y)| (s - y).powi(2)).sum();
    let sigma2 = sse / n.saturating_sub(p).max(1) as f64;
    (jacobian.transpose() * jacobian).try_inverse().map_or_else(
        || DMatrix::from_element(p, p, f64::INFINITY),
        |c| c * sigma2,
    )
}

/// Gauss–Newton steps after the passes of a fit: the passes land near the output-error optimum,
/// these reach it (lightly damped, finely sampled dynamics and a noisy or coarse reading leave
/// the passes short of it).
const fn gauss_newton_steps(passes: usize) -> usize {
    2 * passes
}

/// Step halvings tried before a Gauss–Newton step counts as failed.
const STEP_HALVINGS: usize = 4;

/// Relative free-run error gain below which the Gauss–Newton iteration stops.
const GAUSS_NEWTON_TOLERANCE: f64 = 1e-4;

/// Up to `steps` damped Gauss–Newton steps on the free-run training error of `best` (each full
/// step halved until the error falls); `best` keeps the lowest error reached and its leading
/// `kept` coefficients.
fn refine_output_error(best: &mut Fitted, train: &Record, steps: usize, kept: usize) {
    let structure = best.model.structure.clone();
    let scales = best.model.scales;
    // The free run of `best`, carried from the step that accepted it.
    let mut run = best.model.simulate(train);
    for _ in 0..steps {
        let Some(current) = run.take() else {
            return;
        };
        let step = if kept > 0 {
            structure.gauss_newton_kept(train, &scales, &best.model.theta, &current, kept)
        } else {
            structure.gauss_newton(train, &scales, &best.model.theta, &current)
        };
        let Some(ls) = step else {
            return;
        };
        let mut step = 1.0;
        let mut accepted = None;
        for _ in 0..=STEP_HALVINGS {
            let theta: Vec<f64> = best
                .model
                .theta
                .iter()
                .zip(&ls.theta)
                .map(|(t, g)| t + step * (g - t))
                .collect();
            let model = Model {
                structure: structure.clone(),
                theta,
                scales,
            };
            if let Some(sim) = model.simulate(train) {
                let rms = settled_rms(&sim, &train.y);
                if rms < best.train_rms {
                    accepted = Some((model, rms, sim));
                    break;
                }
            }
            step *= 0.5;
        }
        let Some((model, rms, sim)) = accepted else {
            return;
        };
        let gain = 1.0 - rms / best.train_rms;
        *best = Fitted {
            model,
            std: ls.std,
            train_rms: rms,
        };
        if gain < GAUSS_NEWTON_TOLERANCE {
            return;
        }
        run = Some(sim);
    }
}
