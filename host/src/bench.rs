//! `plantlab bench`: the benchmarks that need no outside peer, one figure a line
//! (`name: value unit`), optionally as JSON. QEMU figures are measured when QEMU and the MCU
//! target are available (skipped with a note otherwise, or with `--no-qemu`).

use crate::demo::{demo_plant, Trajectory, DT_S};
use plantlab_hil::plant::piezo_stage::PiezoStage;
use plantlab_hil::qemu::{self, Qemu, QemuOptions};
use plantlab_hil::runner::{RunOptions, RunStats};
use plantlab_hil::session::{FirmwareChoice, Session};
use plantlab_hil::transport::{LinkError, Transport};
use plantlab_shared::params::PiezoStageParams;
use plantlab_shared::{Actuate, ActuateFlags, Channels, ControllerConfig, Frame, Sensor};
use serde::Serialize;
use std::time::{Duration, Instant};

/// One measured figure.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Figure {
    /// Name, e.g. `hil_inproc_steps_per_s`.
    pub name: String,
    /// Value.
    pub value: f64,
    /// Unit, e.g. `steps/s`.
    pub unit: String,
}

impl Figure {
    fn new(name: &str, value: f64, unit: &str) -> Self {
        Self {
            name: name.into(),
            value,
            unit: unit.into(),
        }
    }

    /// `name: value unit`, integers without decimals.
    pub fn line(&self) -> String {
        if self.value.fract() == 0.0 || self.value.abs() >= 100.0 {
            format!("{}: {:.0} {}", self.name, self.value, self.unit)
        } else {
            format!("{}: {:.2} {}", self.name, self.value, self.unit)
        }
    }
}

/// Benchmark settings.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Lockstep periods of the in-process throughput run.
    pub inproc_steps: usize,
    /// Lockstep periods of the QEMU run (and round trips of the echo run).
    pub qemu_steps: usize,
    /// Skip the QEMU figures.
    pub no_qemu: bool,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            inproc_steps: 1_000_000,
            qemu_steps: 1_000,
            no_qemu: false,
        }
    }
}

/// Full-stroke piezo-stage Sensor and Actuate frames, encoded as the lockstep sends them.
pub fn piezo_wire_frames() -> (Vec<u8>, Vec<u8>) {
    let ch = |v: i32| Channels::from_slice(&[v, v]).unwrap_or_default();
    let sensor = Frame::Sensor(Sensor {
        seq: 99_999,
        t_us: 9_999_900,
        y: ch(108_000),
        r: ch(108_000),
    });
    let actuate = Frame::Actuate(Actuate {
        seq: 99_999,
        u: ch(65_535),
        cost: 500,
        flags: ActuateFlags(0),
    });
    let encode = |frame: &Frame| {
        let mut buf = [0u8; plantlab_shared::MAX_FRAME_LEN];
        let n = frame.encode(&mut buf).unwrap_or(0);
        buf[..n].to_vec()
    };
    (encode(&sensor), encode(&actuate))
}

/// What one lockstep measurement gives.
struct Lockstep {
    stats: RunStats,
    /// Step costs of the answered periods, ascending.
    costs: Vec<u32>,
    /// The firmware's cost clock, Hz (0: nanoseconds).
    cost_clock_hz: u32,
    /// `-icount shift` when under QEMU.
    icount_shift: Option<u32>,
}

impl Lockstep {
    fn median_cost(&self) -> u32 {
        self.costs.get(self.costs.len() / 2).copied().unwrap_or(0)
    }

    fn max_cost(&self) -> u32 {
        self.costs.last().copied().unwrap_or(0)
    }
}

/// Open `choice` and run `steps` lockstep periods (the sinusoid, repeated); the session (and
/// any QEMU) is closed again before this returns.
fn measure_lockstep(choice: &FirmwareChoice, steps: usize) -> anyhow::Result<Lockstep> {
    let mut session = Session::open(choice)?;
    let mut plant = PiezoStage::new(demo_plant(false))?;
    let controller = ControllerConfig::PiezoStage(PiezoStageParams::seed1(true));
    let period = Trajectory::Sine.duration_s();
    let reference = |t: f64, r: &mut [f64]| Trajectory::Sine.reference(t % period, r);
    let opts = RunOptions {
        dt_s: DT_S,
        steps,
        seed: 1,
        response_timeout: choice.response_timeout(),
    };
    let mut costs = Vec::with_capacity(steps);
    let stats = session.run(&controller, &mut plant, &reference, &opts, |s| {
        if s.answered {
            costs.push(s.cost)
        }
    })?;
    costs.sort_unstable();
    Ok(Lockstep {
        stats,
        costs,
        cost_clock_hz: session.hello().cost_clock_hz,
        icount_shift: session.icount_shift(),
    })
}

/// Round trips per second of `frame`-sized messages through the echo firmware.
fn echo_ceiling(round_trips: usize, frame: &[u8]) -> Result<f64, LinkError> {
    let elf = qemu::build_firmware(qemu::ECHO_BIN)?;
    let mut q = Qemu::launch(&elf, &QemuOptions::default())?;
    let mut t = q
        .take_transport()
        .ok_or_else(|| LinkError::Firmware("no QEMU transport".into()))?;
    let mut buf = [0u8; 256];
    let start = Instant::now();
    for _ in 0..round_trips {
        t.send(frame)?;
        let mut got = 0;
        let deadline = Instant::now() + Duration::from_secs(2);
        while got < frame.len() {
            let n = t.recv(&mut buf, deadline)?;
            if n == 0 {
                return Err(LinkError::Timeout {
                    what: "echo",
                    waited: Duration::from_secs(2),
                    transport: t.describe(),
                });
            }
            got += n;
        }
    }
    Ok(round_trips as f64 / start.elapsed().as_secs_f64())
}

/// Wall time of one diagnosis (linear nominal, every candidate) of a record of `samples`: a
/// 400 rad/s, ζ = 0.3 plant at 1 kHz behind an input saturation, driven by pseudo-random steps,
/// with output noise.
pub fn diagnose_seconds(samples: usize) -> anyhow::Result<f64> {
    use crate::diagnose::{data::Record, diagnose, nominal::zoh_discretise, NominalSpec};
    let dt_s = 1e-3;
    let tf =
        zoh_discretise(&[160_000.0], &[1.0, 240.0, 160_000.0], dt_s).map_err(anyhow::Error::msg)?;
    // A linear congruential sequence: reproducible levels and hold times without a generator crate.
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut u = Vec::with_capacity(samples);
    while u.len() < samples {
        let level = 2.0 * next() - 1.0;
        let hold = 20 + (next() * 60.0) as usize;
        u.extend(std::iter::repeat_n(level, hold));
    }
    u.truncate(samples);
    let v: Vec<f64> = u.iter().map(|x| x.clamp(-0.6, 0.6)).collect();
    let y = tf
        .simulate(&v)
        .into_iter()
        .map(|y| y + 0.01 * (next() - 0.5))
        .collect();
    let record = Record::new("bench", dt_s, u, y);
    let start = Instant::now();
    diagnose(record, None, &NominalSpec::Linear)?;
    Ok(start.elapsed().as_secs_f64())
}

/// Run the benchmarks; `note` receives progress and skip notices.
pub fn run_bench(opts: &BenchOptions, mut note: impl FnMut(&str)) -> anyhow::Result<Vec<Figure>> {
    let (sensor, actuate) = piezo_wire_frames();
    let mut figures = vec![
        Figure::new("frame_sensor_bytes", sensor.len() as f64, "bytes"),
        Figure::new("frame_actuate_bytes", actuate.len() as f64, "bytes"),
    ];

    note(&format!(
        "in-process lockstep, {} steps …",
        opts.inproc_steps
    ));
    let inproc = measure_lockstep(&FirmwareChoice::InProcess, opts.inproc_steps)?;
    figures.push(Figure::new(
        "hil_inproc_steps_per_s",
        inproc.stats.steps_per_s().round(),
        "steps/s",
    ));
    figures.push(Figure::new(
        "firmware_host_step_ns",
        inproc.median_cost() as f64,
        "ns (median, in-process law step)",
    ));

    note("diagnosis of a 25,000-sample record, every candidate …");
    figures.push(Figure::new(
        "diagnose_25k_s",
        diagnose_seconds(25_000)?,
        "s",
    ));

    if opts.no_qemu {
        note("QEMU figures skipped (--no-qemu)");
        return Ok(figures);
    }
    match qemu_figures(opts, &sensor, &mut note) {
        Ok(mut f) => figures.append(&mut f),
        Err(e) => note(&format!("QEMU figures skipped: {e:#}")),
    }
    Ok(figures)
}

fn qemu_figures(
    opts: &BenchOptions,
    sensor: &[u8],
    note: &mut impl FnMut(&str),
) -> anyhow::Result<Vec<Figure>> {
    note(&format!("QEMU lockstep, {} steps …", opts.qemu_steps));
    let elf = qemu::build_firmware(qemu::FIRMWARE_BIN)?;
    let size = qemu::image_size(&elf)?;
    let run = measure_lockstep(&FirmwareChoice::Qemu { elf: Some(elf) }, opts.qemu_steps)?;
    let shift = run.icount_shift.unwrap_or(qemu::ICOUNT_SHIFT);
    let instructions = |ticks| qemu::ticks_to_instructions(ticks, run.cost_clock_hz, shift);
    note(&format!("QEMU echo, {} round trips …", opts.qemu_steps));
    let ceiling = echo_ceiling(opts.qemu_steps, sensor)?;
    let steps_per_s = run.stats.steps_per_s();
    Ok(vec![
        Figure::new("hil_qemu_steps_per_s", steps_per_s.round(), "steps/s"),
        Figure::new(
            "hil_qemu_echo_ceiling_per_s",
            ceiling.round(),
            "round trips/s",
        ),
        Figure::new(
            "hil_qemu_vs_echo_percent",
            (100.0 * steps_per_s / ceiling).round(),
            "%",
        ),
        Figure::new(
            "firmware_step_instructions",
            instructions(run.median_cost()).round(),
            "instructions (median, Cortex-M4, QEMU icount)",
        ),
        Figure::new(
            "firmware_step_instructions_per_axis",
            (instructions(run.median_cost()) / PiezoStageParams::seed1(true).axes.len() as f64)
                .round(),
            "instructions (median 2-axis step / 2, call overhead included)",
        ),
        Figure::new(
            "firmware_step_instructions_max",
            instructions(run.max_cost()).round(),
            "instructions",
        ),
        Figure::new("mcu_flash_bytes", size.flash as f64, "bytes"),
        Figure::new("mcu_static_ram_bytes", size.static_ram as f64, "bytes"),
    ])
}
