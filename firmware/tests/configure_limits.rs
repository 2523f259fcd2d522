//! One validation for host and firmware: a configuration that `plantlab_shared`'s `validate`
//! accepts is accepted by the firmware's `App` (in-process, over the wire bytes), and one it
//! refuses is refused by the firmware with the same field path. The parameters are drawn around
//! every limit of `plantlab_shared::params::limits` (one `f32` step either side, on it, well
//! inside and far outside), so that a limit the host states differently from what the firmware's
//! fixed point holds fails here.

use plantlab_firmware::app::{App, CycleCounter};
use plantlab_shared::params::limits::*;
use plantlab_shared::params::{
    BoucWenParams, LoopIo, PiezoStageParams, PrandtlIshlinskiiModel, PrandtlIshlinskiiParams,
    MAX_PLAY_OPERATORS,
};
use plantlab_shared::{
    Configure, ControllerConfig, ErrorCode, Frame, FrameDecoder, LinkConfig, MAX_FRAME_LEN,
};
use proptest::prelude::*;

/// A cycle counter that never moves.
struct Still;

impl CycleCounter for Still {
    fn now(&mut self) -> u32 {
        0
    }
    fn since(&mut self, _start: u32) -> u32 {
        0
    }
    fn clock_hz(&self) -> u32 {
        1
    }
}

/// What the firmware writes.
#[derive(Default)]
struct Sink(Vec<u8>);

impl embedded_io::ErrorType for Sink {
    type Error = core::convert::Infallible;
}

impl embedded_io::Write for Sink {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// The firmware's answer to `controller`: `Ok` when configured, or the refused field.
fn firmware_answer(controller: &ControllerConfig) -> Result<(), String> {
    let mut app = App::new("plantlab-fw-test", Still);
    let mut out = Sink::default();
    app.start(0, &mut out).unwrap();
    out.0.clear();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = Frame::Configure(Configure {
        link: LinkConfig::default(),
        controller: controller.clone(),
    })
    .encode(&mut buf)
    .unwrap();
    app.on_bytes(&buf[..n], 0, &mut out).unwrap();
    let mut frames = Vec::new();
    FrameDecoder::new().feed(&out.0, |f| frames.push(f.unwrap()));
    match &frames[..] {
        [Frame::Status(s)] if s.configured && !s.failsafe => Ok(()),
        [Frame::Error(e)] => {
            assert_eq!(e.code, ErrorCode::BadConfiguration);
            Err(e.field.to_string())
        }
        other => panic!("Configure answered {other:?}"),
    }
}

/// Shared's verdict and the firmware's agree, field path included.
fn same_verdict(controller: &ControllerConfig) -> Result<(), TestCaseError> {
    let host = controller.validate().map_err(|e| e.field.to_string());
    let firmware = firmware_answer(controller);
    prop_assert_eq!(&host, &firmware, "{:?}", controller);
    Ok(())
}

/// A factor that puts a value on a limit, one `f32` step either side of it, well inside, or far
/// outside (and now and then a value that is no number).
fn around_one() -> impl Strategy<Value = f32> {
    prop_oneof![
        3 => Just(1.0f32),
        3 => Just(1.0 - f32::EPSILON / 2.0),
        3 => Just(1.0 + f32::EPSILON),
        2 => Just(1.0 - 4.0 * f32::EPSILON),
        2 => Just(1.0 + 4.0 * f32::EPSILON),
        4 => 0.01f32..1.0,
        2 => 1.0f32..100.0,
        1 => Just(0.0f32),
        1 => Just(-1.0f32),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
    ]
}

/// `typical` most of the time, else `limit` times [`around_one`].
fn near(typical: f32, limit: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        2 => Just(typical),
        3 => around_one().prop_map(move |f| limit * f),
    ]
}

prop_compose! {
    /// The seed-1 stage with its parameters drawn around the limits.
    fn piezo_stage()(
        dt_s in near(1e-4, 1.0),
        sensor_lsb_m in near(1e-9, 1e-3),
        dac_lsb_v in prop_oneof![
            Just(180.0 / 65_535.0), near(180.0 / 65_535.0, MIN_FIXED_POINT_DAC_LSB_V), near(0.01, 1.0)
        ],
        feedforward in any::<bool>(),
        axis in (around_one(), around_one(), near(-30.0, -MAX_FIXED_POINT_DRIVE_V), 0usize..4,
                 around_one(), near(0.0, 1.0), around_one()),
        bouc_wen in (near(0.42, MAX_BOUC_WEN_ALPHA), around_one(), near(0.0014, 0.2), 0usize..3),
        on_y in any::<bool>(),
    ) -> PiezoStageParams {
        let mut p = PiezoStageParams::seed1(feedforward);
        (p.dt_s, p.sensor_lsb_m, p.dac_lsb_v) = (dt_s, sensor_lsb_m, dac_lsb_v);
        let lsb = f64::from(sensor_lsb_m);
        let (kp_f, ki_f, u_min, span_kind, span_f, u_safe_f, gain_f) = axis;
        let a = &mut p.axes[usize::from(on_y)];
        // Gains at fractions of their limits per count (or the seed's, with factor 1/limit).
        a.kp_v_per_m = (MAX_PI_KP_V_PER_COUNT / lsb) as f32 * kp_f;
        a.ki_v_per_m_s = (MAX_PI_KI_DT_V_PER_COUNT / (f64::from(dt_s) * lsb)) as f32 * ki_f;
        a.u_min_v = u_min;
        a.u_max_v = match span_kind {
            0 => MAX_FIXED_POINT_DRIVE_V * span_f,
            1 => u_min + MAX_PI_SPAN_V * span_f,
            2 => u_min + MAX_BOUC_WEN_SPAN_V * span_f,
            _ => u_min + MIN_FIXED_POINT_SPAN_V * span_f,
        };
        a.u_safe_v = a.u_min_v + (a.u_max_v - a.u_min_v) * u_safe_f;
        a.gain_m_per_v = (lsb / MAX_BOUC_WEN_V_PER_COUNT) as f32 * gain_f
            + if gain_f > 1e3 { 0.0 } else { 9.072e-7 * u_safe_f };
        let (alpha, beta_f, gamma, beta_kind) = bouc_wen;
        let beta = match beta_kind {
            0 => (MAX_BOUC_WEN_RESTORING_PER_V as f32 - gamma.abs()) * beta_f,
            1 => (alpha / MAX_BOUC_WEN_H_V + gamma.abs()) / beta_f,
            _ => gamma.abs() * beta_f,
        };
        a.bouc_wen = BoucWenParams { alpha, beta_per_v: beta, gamma_per_v: gamma };
        p
    }
}

prop_compose! {
    /// A Prandtl–Ishlinskii feedforward with its drive, gains and model drawn around the limits.
    fn prandtl_ishlinskii()(
        sensor_lsb in near(1e-7, 1e-3),
        dac_lsb in near(150.0 / 65_535.0, MIN_FIXED_POINT_DAC_LSB_V),
        u_min in near(0.0, -MAX_FIXED_POINT_DRIVE_V),
        span in (0usize..3, around_one()),
        gains in (around_one(), around_one()),
        first_weight in prop_oneof![Just(2.6e-6f32), around_one()],
        operators in 1usize..=MAX_PLAY_OPERATORS,
        top_threshold in near(135.0, MAX_FIXED_POINT_DRIVE_V),
    ) -> PrandtlIshlinskiiParams {
        let lsb = f64::from(sensor_lsb);
        let dt_s = 1e-4f32;
        let u_max = match span.0 {
            0 => MAX_FIXED_POINT_DRIVE_V * span.1,
            1 => u_min + MAX_PI_SPAN_V * span.1,
            _ => u_min + MIN_FIXED_POINT_SPAN_V * span.1,
        };
        // The inverse's first weight is 1/w_0: at the limit when w_0·limit = sensor_lsb.
        let w0 = if first_weight == 2.6e-6 {
            first_weight
        } else {
            sensor_lsb / MAX_PLAY_INVERSE_V_PER_COUNT * first_weight
        };
        let step = top_threshold / operators.max(2) as f32;
        PrandtlIshlinskiiParams {
            io: LoopIo { dt_s, sensor_lsb, dac_lsb, u_min, u_max, u_safe: u_min },
            kp_v_per_m: (MAX_PI_KP_V_PER_COUNT / lsb) as f32 * gains.0,
            ki_v_per_m_s: (MAX_PI_KI_DT_V_PER_COUNT / (f64::from(dt_s) * lsb)) as f32 * gains.1,
            model: PrandtlIshlinskiiModel {
                thresholds_v: (0..operators).map(|i| step * i as f32).collect(),
                weights_m_per_v: (0..operators)
                    .map(|i| if i == 0 { w0 } else { 0.2e-6 * (-0.2 * i as f32).exp() })
                    .collect(),
            },
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4_000))]

    #[test]
    fn piezo_stage_is_judged_alike_by_host_and_firmware(p in piezo_stage()) {
        same_verdict(&ControllerConfig::PiezoStage(p))?;
    }

    #[test]
    fn prandtl_ishlinskii_is_judged_alike_by_host_and_firmware(p in prandtl_ishlinskii()) {
        same_verdict(&ControllerConfig::PrandtlIshlinskii(p))?;
    }
}

/// Both outcomes occur for every limit the draws aim at, so the property above is not
/// vacuous: the seed sets are accepted, and each limit crossed by one `f32` step is refused by
/// both sides with its field.
#[test]
fn each_limit_crossed_is_refused_alike() {
    let seed = PiezoStageParams::seed1(true);
    same_verdict(&ControllerConfig::PiezoStage(seed)).unwrap();
    assert_eq!(firmware_answer(&ControllerConfig::PiezoStage(seed)), Ok(()));
    let up = |v: f32| v * (1.0 + f32::EPSILON);
    let mut cases: Vec<(PiezoStageParams, &str)> = Vec::new();
    let mut p = seed;
    p.axes[0].u_max_v = up(MAX_FIXED_POINT_DRIVE_V);
    p.feedforward = false;
    p.axes[0].u_min_v = p.axes[0].u_max_v - 100.0;
    cases.push((p, "axes[0].u_max_v"));
    let mut p = seed;
    p.axes[1].u_max_v = p.axes[1].u_min_v + up(MAX_BOUC_WEN_SPAN_V);
    cases.push((p, "axes[1].u_max_v"));
    let mut p = seed;
    p.feedforward = false;
    p.axes[1].u_max_v = p.axes[1].u_min_v + up(MAX_PI_SPAN_V);
    cases.push((p, "axes[1].u_max_v"));
    let mut p = seed;
    p.dac_lsb_v = MIN_FIXED_POINT_DAC_LSB_V;
    cases.push((p, "dac_lsb_v"));
    let mut p = seed;
    p.axes[0].kp_v_per_m = up((MAX_PI_KP_V_PER_COUNT / f64::from(p.sensor_lsb_m)) as f32);
    cases.push((p, "axes[0].kp_v_per_m"));
    let mut p = seed;
    p.axes[0].bouc_wen.beta_per_v = 0.5;
    cases.push((p, "axes[0].bouc_wen.beta_per_v"));
    for (p, field) in cases {
        let config = ControllerConfig::PiezoStage(p);
        assert_eq!(config.validate().map_err(|e| e.field), Err(field));
        assert_eq!(firmware_answer(&config), Err(field.to_string()));
    }
}
