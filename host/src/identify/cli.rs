//! `plantlab identify …`: the identification subcommands (arguments, progress, JSON and plots).

use super::commands::{self, ArxArgs, FrfArgs, HysteresisArgs, ShipArgs};
use super::search_space::check_range;
use super::{bouc_wen, emps, lugre, progress};
use crate::output::{check_dir, check_file, Outputs};
use crate::table::TableError;
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};

/// The data files and output of a benchmark fit.
#[derive(Debug, Args)]
pub struct Files {
    /// Training CSV (the benchmark's columns, see the subcommand).
    #[arg(long)]
    pub train: PathBuf,
    /// Test CSV (same columns); repeat for several.
    #[arg(long, required = true)]
    pub test: Vec<PathBuf>,
    /// Where to write the JSON report (`params`, `tests`).
    #[arg(long)]
    pub json: PathBuf,
}

/// The identification methods run on data files.
#[derive(Debug, Subcommand)]
pub enum Method {
    /// Bouc–Wen benchmark: grey-box fit of mL, cL, kL, α, γ, δ (β = 1e3, ν = 1 fixed: with ν = 1
    /// only βγ and βδ are identifiable) by PSO + Nelder–Mead on a training record, then the
    /// free-run simulation RMSE on each test record. A record whose first output is zero is
    /// simulated from rest, any other as a steady-state period.
    ///
    /// Columns `u` (N) and `y` (m), 750 Hz; JSON `tests` [{file, rmse}].
    BoucWen {
        /// Training and test files, JSON output.
        #[command(flatten)]
        files: Files,
        /// Folder for measured-vs-model SVG plots, one per test file.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Training samples used, from the start of the record (1 up to the record's length).
        #[arg(long, default_value_t = 8192)]
        train_samples: usize,
        /// PSO swarm size (2..=10000).
        #[arg(long, default_value_t = 40)]
        particles: usize,
        /// PSO iterations (1..=1000000).
        #[arg(long, default_value_t = 200)]
        iterations: usize,
        /// PSO random seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Nelder–Mead iteration budget per restart (1..=10000000).
        #[arg(long, default_value_t = 2000)]
        refine_iterations: u64,
    },
    /// EMPS benchmark: IDIM least squares of M, Fv, Fc and offset on the training record, then
    /// the closed loop simulated from `qg` (and `pulses_N`) on each test record; relative errors
    /// of position and force as the benchmark defines them (100·‖y − ŷ‖/‖y‖ %).
    ///
    /// Columns `t, qm, qg, vir, force_N(gtau*vir)` and optional `pulses_N`; JSON `params`
    /// {M, Fv, Fc, offset}, `tests` [{file, position_relerr_pct, force_relerr_pct}].
    Emps {
        /// Training and test files, JSON output.
        #[command(flatten)]
        files: Files,
        /// Cost evaluations of each Cuttlefish output-error fit on the closed-loop simulation
        /// (Coulomb + viscous, then LuGre on top); 0 skips them (at most 10000000).
        #[arg(long, default_value_t = 2000)]
        oe_evaluations: usize,
    },
    /// Seed-2 LuGre joint friction: static parameters (Fc, Fs, ωs, σ2) from 40 constant-velocity
    /// torque samples up to ±8 rad/s, then σ0, σ1 from a pre-sliding response (constant torque
    /// below breakaway), each stage by CFA, GSO and PSO at the same evaluation budget in the
    /// same box (ωs on a log axis). The samples are
    /// the seed's joint (its CFA values) with seeded noise (1e-3 N·m, 1e-5 rad). Prints the
    /// identified parameters and the best cost reached against evaluations.
    Lugre {
        /// Cost evaluations per optimiser and stage (100..=10000000: the first checkpoint of
        /// the comparison is at 100).
        #[arg(long, default_value_t = 4000)]
        evaluations: usize,
        /// Seed of the noise and of the optimisers.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write the parameters and traces as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Folder for the cost-vs-evaluations SVG (`lugre_comparison.svg`).
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// 2nd-order transfer function from frequency-response data (seed 5).
    Frf(FrfArgs),
    /// Closed inner loop by least-squares ARX, mapped to (a s + b)/(s^2 + c s + d) (seed 3).
    Arx(ArxArgs),
    /// Hysteresis: Prandtl–Ishlinskii vs BP vs GA-BP network, seed-5 metrics (seed 5).
    Hysteresis(HysteresisArgs),
    /// Ship heave–pitch matrices, GA vs least squares on the seed's split (seed 4).
    Ship(ShipArgs),
}

/// One optimiser's result in the LuGre JSON.
#[derive(serde::Serialize)]
struct LugreRunJson<'a> {
    optimiser: &'static str,
    params: &'a lugre::LuGre,
    static_cost: f64,
    dynamic_cost: f64,
    static_trace: &'a [(usize, f64)],
    dynamic_trace: &'a [(usize, f64)],
}

/// Print the EMPS report as a table.
fn print_emps(rep: &emps::Report) {
    let (p, r, d) = (&rep.params, &rep.reference, &rep.deviation_pct);
    crate::stdoutln!(
        "{:<8}{:>14}{:>14}{:>10}",
        "param",
        "identified",
        "reference",
        "dev %"
    );
    for (name, a, b, c) in [
        ("M", p.m, r.m, d.m),
        ("Fv", p.fv, r.fv, d.fv),
        ("Fc", p.fc, r.fc, d.fc),
        ("offset", p.offset, r.offset, d.offset),
    ] {
        crate::stdoutln!("{name:<8}{a:>14.4}{b:>14.4}{c:>10.3}");
    }
    crate::stdoutln!(
        "train {}: position {:.5} %, force {:.3} %",
        rep.train_file,
        rep.train.position_pct,
        rep.train.force_pct
    );
    for t in &rep.tests {
        crate::stdoutln!(
            "test {}: position {:.5} % (reference params {:.5} %), force {:.3} % ({:.3} %)",
            t.file,
            t.position_relerr_pct,
            t.reference_position_relerr_pct,
            t.force_relerr_pct,
            t.reference_force_relerr_pct
        );
    }
    if let Some(oe) = &rep.output_error {
        let c = &oe.coulomb_viscous;
        crate::stdoutln!(
            "CFA output error, Coulomb + viscous: M {:.4}, Fv {:.4}, Fc {:.4}, offset {:.4}",
            c.m,
            c.fv,
            c.fc,
            c.offset
        );
        let l = &oe.lugre;
        crate::stdoutln!(
            "CFA output error, LuGre on top: Fs {:.4}, vs {:.5}, sigma0 {:.4e}, sigma1 {:.4}",
            l.fs,
            l.ws,
            l.sigma0,
            l.sigma1
        );
        for ((t, cv), lg) in rep
            .tests
            .iter()
            .zip(&oe.coulomb_viscous_tests)
            .zip(&oe.lugre_tests)
        {
            crate::stdoutln!(
                "test {}: Coulomb + viscous position {:.5} %, force {:.3} %; LuGre position {:.5} %, force {:.3} %",
                t.file, cv.position_pct, cv.force_pct, lg.position_pct, lg.force_pct
            );
        }
    }
}

/// Read several records, failing on the first bad one.
fn read_all<T>(
    paths: &[PathBuf],
    read: impl Fn(&Path) -> Result<T, TableError>,
) -> Result<Vec<T>, TableError> {
    paths.iter().map(|p| read(p)).collect()
}

/// File stem for plot names.
fn stem(path: &Path) -> String {
    path.file_stem()
        .map_or_else(|| "record".into(), |s| s.to_string_lossy().into_owned())
}

/// Run one identification subcommand; results go to stdout, progress to stderr.
pub fn run(method: Method) -> anyhow::Result<()> {
    match method {
        Method::Frf(args) => {
            crate::stdout!("{}", commands::run_frf(&args)?);
            Ok(())
        }
        Method::Arx(args) => {
            crate::stdout!("{}", commands::run_arx(&args)?);
            Ok(())
        }
        Method::Hysteresis(args) => {
            crate::stdout!("{}", commands::run_hysteresis(&args)?);
            Ok(())
        }
        Method::Ship(args) => {
            crate::stdout!("{}", commands::run_ship(&args)?);
            Ok(())
        }
        Method::BoucWen {
            files: Files { train, test, json },
            report,
            train_samples,
            particles,
            iterations,
            seed,
            refine_iterations,
        } => {
            check_file(&json)?;
            if let Some(dir) = &report {
                check_dir(dir)?;
            }
            check_range("particles", particles, 2, 10_000)?;
            check_range("iterations", iterations, 1, 1_000_000)?;
            check_range("refine-iterations", refine_iterations, 1, 10_000_000)?;
            let train = bouc_wen::Record::read(&train)?;
            // Up to the training record's samples.
            check_range("train-samples", train_samples, 1, train.y.len())?;
            let tests = read_all(&test, bouc_wen::Record::read)?;
            let mut settings = bouc_wen::FitSettings {
                train_samples,
                ..bouc_wen::FitSettings::default()
            };
            settings.pso.particles = particles;
            settings.pso.iterations = iterations;
            settings.pso.seed = seed;
            settings.refine.max_iterations = refine_iterations;
            let bar = progress::bar(iterations as u64, "PSO");
            let fit = bouc_wen::fit(&train, &settings, |i, _| bar.set_position(i as u64))?;
            bar.finish_and_clear();
            eprintln!(
                "PSO {}; refinement {}",
                fit.global.summary(),
                fit.refined.summary()
            );
            let (rep, sims) = bouc_wen::report(&train, &fit, &tests);
            let mut outputs = Outputs::new();
            outputs.add(&json, serde_json::to_string_pretty(&rep)?);
            if let Some(dir) = &report {
                for (t, y) in tests.iter().zip(&sims) {
                    let path = dir.join(format!("bouc_wen_{}.svg", stem(&t.path)));
                    outputs.add(path, bouc_wen::plot_test(t, y, 1500)?);
                }
            }
            let written = outputs.commit()?;
            let p = &rep.params;
            crate::stdoutln!("{:<8}{:>14}{:>14}", "param", "identified", "true");
            let t = &rep.true_params;
            for (name, a, b) in [
                ("mL", p.m_l, t.m_l),
                ("cL", p.c_l, t.c_l),
                ("kL", p.k_l, t.k_l),
                ("alpha", p.alpha, t.alpha),
                ("beta*", p.beta, t.beta),
                ("gamma", p.gamma, t.gamma),
                ("delta", p.delta, t.delta),
            ] {
                crate::stdoutln!("{name:<8}{a:>14.6}{b:>14.6}");
            }
            crate::stdoutln!("(* held fixed)  training MSE {:.4e} m²", rep.train_mse);
            for r in &rep.tests {
                crate::stdoutln!("test {}: simulation RMSE {:.4e} m", r.file, r.rmse);
            }
            for path in written.iter().skip(1) {
                crate::stdoutln!("wrote {}", path.display());
            }
            Ok(())
        }
        Method::Lugre {
            evaluations,
            seed,
            json,
            report,
        } => {
            if let Some(path) = &json {
                check_file(path)?;
            }
            if let Some(dir) = &report {
                check_dir(dir)?;
            }
            check_range("evaluations", evaluations, 100, 10_000_000)?;
            let runs = lugre::identify_seed2(evaluations, seed)?;
            crate::stdout!("{}", lugre::comparison_table(&runs, evaluations));
            let mut outputs = Outputs::new();
            if let Some(path) = json {
                let rows: Vec<LugreRunJson> = runs
                    .iter()
                    .map(|r| LugreRunJson {
                        optimiser: r.optimiser.name(),
                        params: &r.params,
                        static_cost: r.static_stage.cost,
                        dynamic_cost: r.dynamic_stage.cost,
                        static_trace: &r.static_stage.trace,
                        dynamic_trace: &r.dynamic_stage.trace,
                    })
                    .collect();
                outputs.add(path, serde_json::to_string_pretty(&rows)?);
            }
            if let Some(dir) = report {
                let path = dir.join("lugre_comparison.svg");
                outputs.add(&path, lugre::plot_comparison(&runs)?);
                outputs.commit()?;
                crate::stdoutln!("wrote {}", path.display());
            } else {
                outputs.commit()?;
            }
            Ok(())
        }
        Method::Emps {
            files: Files { train, test, json },
            oe_evaluations,
        } => {
            check_file(&json)?;
            check_range("oe-evaluations", oe_evaluations, 0, 10_000_000)?;
            let train = emps::Record::read(&train)?;
            let tests = read_all(&test, emps::Record::read)?;
            let mut rep = emps::identify(&train, &tests)?;
            if oe_evaluations > 0 {
                let fits = emps::output_error_fits(&train, &tests, &rep.params, oe_evaluations, 1)?;
                rep.output_error = Some(fits);
            }
            let mut outputs = Outputs::new();
            outputs.add(&json, serde_json::to_string_pretty(&rep)?);
            outputs.commit()?;
            print_emps(&rep);
            Ok(())
        }
    }
}
