//! MLP inverse-model feedforward (seed 5's GA-BP network, 3-12-1), in `f32`.
//!
//! `x = [r(t), r(t − T), u(t − T)]∘input_scale`, `h_j = 1/(1 + exp(−(W_j·x + b_j)))`,
//! `u = Σ w_j·h_j + b_out`, clamped to the drive limits (the previous drive fed back is the
//! clamped one). The network and its weights are the host's (trained there); the firmware only
//! evaluates it: 36 + 12 multiply-adds, 12 exponentials and 12 divisions a step.

use crate::controller::{Controller, StepFlags};
use crate::fastmath::exp;
use crate::loop_io::LoopScale;
use crate::pid::bad_config;
use plantlab_shared::params::{MlpParams, MLP_HIDDEN, MLP_INPUTS};
use plantlab_shared::{Channels, ErrorReport};

/// Immutable weights.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Network {
    input_scale: [f32; MLP_INPUTS],
    hidden: [([f32; MLP_INPUTS], f32); MLP_HIDDEN],
    output: [f32; MLP_HIDDEN],
    output_bias: f32,
}

/// The configured MLP feedforward on channel 0, with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    io: LoopScale,
    net: Network,
    /// `r(t − T)`, in m; `None` before the first step.
    previous_reference: Option<f32>,
    /// `u(t − T)`, in V.
    previous_drive: f32,
}

impl Mlp {
    /// Build the law from SI parameters; the first invalid field is reported.
    pub fn new(p: &MlpParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(bad_config)?;
        let mut hidden = [([0.0; MLP_INPUTS], 0.0); MLP_HIDDEN];
        for ((slot, weights), &bias) in hidden
            .iter_mut()
            .zip(p.hidden_weights.chunks_exact(MLP_INPUTS))
            .zip(&p.hidden_biases)
        {
            slot.0.copy_from_slice(weights);
            slot.1 = bias;
        }
        let mut output = [0.0; MLP_HIDDEN];
        output.copy_from_slice(
            p.output_weights
                .get(..MLP_HIDDEN)
                .unwrap_or(&[0.0; MLP_HIDDEN]),
        );
        Ok(Self {
            io: LoopScale::new(&p.io),
            net: Network {
                input_scale: p.input_scale,
                hidden,
                output,
                output_bias: p.output_bias,
            },
            previous_reference: None,
            previous_drive: 0.0,
        })
    }
}

impl Controller for Mlp {
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        let Some((_, r)) = self.io.inputs(y, r) else {
            return self.io.refuse(u);
        };
        let r = self.io.to_si(r);
        let n = &self.net;
        let x = [
            r * n.input_scale[0],
            self.previous_reference.unwrap_or(r) * n.input_scale[1],
            self.previous_drive * n.input_scale[2],
        ];
        let mut drive = n.output_bias;
        for ((weights, bias), &w_out) in n.hidden.iter().zip(&n.output) {
            let activation = weights[0] * x[0] + weights[1] * x[1] + weights[2] * x[2] + bias;
            drive += w_out / (1.0 + exp(-activation));
        }
        let (drive, saturated) = self.io.clamp(drive);
        self.previous_reference = Some(r);
        self.previous_drive = drive;
        let (reference, previous) = (&mut self.previous_reference, &mut self.previous_drive);
        self.io.finish(drive, saturated, u, || {
            *reference = None;
            *previous = 0.0;
        })
    }

    fn safe_output(&self, u: &mut Channels) {
        self.io.safe_output(u);
    }

    fn reset(&mut self) {
        self.previous_reference = None;
        self.previous_drive = 0.0;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use plantlab_shared::params::LoopIo;
    use proptest::prelude::*;

    pub(crate) fn params() -> MlpParams {
        MlpParams::untrained(LoopIo::PIEZO_10KHZ, 0x2545_f491)
    }

    /// The network in f64, from the equations.
    fn reference(p: &MlpParams, x: [f64; 3]) -> f64 {
        let mut u = p.output_bias as f64;
        for j in 0..12 {
            let mut a = p.hidden_biases[j] as f64;
            for (i, (&xi, &scale)) in x.iter().zip(&p.input_scale).enumerate() {
                a += p.hidden_weights[3 * j + i] as f64 * xi * scale as f64;
            }
            u += p.output_weights[j] as f64 / (1.0 + (-a).exp());
        }
        u.clamp(p.io.u_min as f64, p.io.u_max as f64)
    }

    /// Over a 500 µm sinusoid with the drive fed back: within one 16-bit DAC count of the f64
    /// network at every step.
    #[test]
    fn matches_the_f64_network() {
        let p = params();
        let mut law = Mlp::new(&p).unwrap();
        let mut u = Channels::new();
        let (mut r_prev, mut u_prev) = (None::<f64>, 0.0f64);
        let mut worst = 0.0f64;
        for k in 0..5000 {
            let r_counts = (2500.0 * (1.0 - (k as f64 * 0.003).cos())).round() as i32;
            assert!(!law.step(&[0], &[r_counts], &mut u).bad_input);
            let r = r_counts as f64 * 1e-7;
            let want = reference(&p, [r, r_prev.unwrap_or(r), u_prev]);
            let got = u[0] as f64 * 180.0 / 65_535.0;
            worst = worst.max((got - want).abs());
            r_prev = Some(r);
            u_prev = got;
        }
        assert!(worst <= 180.0 / 65_535.0, "worst {worst} V");
    }

    #[test]
    fn missing_weights_are_named() {
        let mut p = params();
        p.hidden_biases.pop();
        assert_eq!(Mlp::new(&p).unwrap_err().field.as_str(), "hidden_biases");
        let mut p = params();
        p.output_weights[3] = f32::NAN;
        assert_eq!(Mlp::new(&p).unwrap_err().field.as_str(), "output_weights");
    }

    proptest! {
        #[test]
        fn any_input_and_weights_stay_within_limits(
            r in prop::collection::vec(any::<i32>(), 1..100),
            scale in prop::array::uniform3(-1e9f32..1e9),
        ) {
            let mut p = params();
            p.input_scale = scale;
            let mut law = Mlp::new(&p).unwrap();
            let mut u = Channels::new();
            for r in r {
                law.step(&[0], &[r], &mut u);
                prop_assert!(u[0] >= -10_923 && u[0] <= 54_613, "{}", u[0]);
            }
        }
    }
}
