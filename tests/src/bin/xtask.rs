//! `cargo xtask test`: set up what the tests need, then run every check and test.
//!
//! 1. the Rust target `thumbv7em-none-eabihf` (rustup), and `qemu-system-arm` (apt-get, when
//!    running as root; otherwise it says what to run);
//! 2. `cargo fmt --check`, clippy with `-D warnings` on the host and on the MCU target;
//! 3. the MCU binaries in release (QEMU and the NUCLEO-F446RE board), the simulator without its
//!    in-process firmware, and the firmware's host builds printing their settings;
//! 4. `cargo test --workspace -- --include-ignored` (QEMU end-to-end tests included).

use anyhow::{bail, Context, Result};
use std::process::Command;

const MCU_TARGET: &str = "thumbv7em-none-eabihf";

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("test") => test(),
        Some("setup") => setup(),
        _ => {
            eprintln!(
                "usage: cargo xtask test    set up, lint, build the MCU images, run every test"
            );
            eprintln!("       cargo xtask setup   only install the MCU target and QEMU");
            return std::process::ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

/// Run `cmd`, echoing it; fail with its name when it fails.
fn run(mut cmd: Command) -> Result<()> {
    eprintln!("xtask: $ {cmd:?}");
    let status = cmd
        .status()
        .with_context(|| format!("cannot start {cmd:?}"))?;
    if !status.success() {
        bail!("{cmd:?} failed ({status})");
    }
    Ok(())
}

fn output_of(program: &str, args: &[&str]) -> Option<String> {
    let out = Command::new(program).args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

fn is_root() -> bool {
    output_of("id", &["-u"]).is_some_and(|s| s.trim() == "0")
}

fn setup() -> Result<()> {
    // rustfmt and clippy, for the lint steps.
    for (probe, component) in [("fmt", "rustfmt"), ("clippy", "clippy")] {
        let present = cargo()
            .args([probe, "--version"])
            .output()
            .is_ok_and(|o| o.status.success());
        if !present {
            let mut cmd = Command::new("rustup");
            cmd.args(["component", "add", component]);
            run(cmd).context(format!(
                "install {component}: rustup component add {component}"
            ))?;
        }
    }
    // The MCU target.
    match output_of("rustup", &["target", "list", "--installed"]) {
        Some(list) if list.lines().any(|l| l.trim() == MCU_TARGET) => {}
        Some(_) => {
            let mut cmd = Command::new("rustup");
            cmd.args(["target", "add", MCU_TARGET]);
            run(cmd).context(format!(
                "install the Rust target: rustup target add {MCU_TARGET}"
            ))?;
        }
        None => bail!(
            "rustup not found: install the Rust target {MCU_TARGET} for your toolchain by hand \
             (with rustup: `rustup target add {MCU_TARGET}`)"
        ),
    }
    // QEMU for the emulated MCU.
    if output_of("qemu-system-arm", &["--version"]).is_none() {
        if is_root() && output_of("apt-get", &["--version"]).is_some() {
            let mut update = Command::new("apt-get");
            update.args(["update", "-qq"]);
            run(update)?;
            let mut install = Command::new("apt-get");
            install
                .args(["install", "-y", "-qq", "qemu-system-arm"])
                .env("DEBIAN_FRONTEND", "noninteractive");
            run(install)?;
        } else {
            bail!(
                "qemu-system-arm is not installed and this runner cannot install it (needs root \
                 and apt-get). Install it, e.g. `sudo apt-get install qemu-system-arm`, then \
                 rerun `cargo xtask test`"
            );
        }
    }
    Ok(())
}

/// Run `cargo ARGS…`.
fn run_cargo(args: &[&str]) -> Result<()> {
    let mut cmd = cargo();
    cmd.args(args);
    run(cmd)
}

fn test() -> Result<()> {
    setup()?;
    let steps: [&[&str]; 10] = [
        &["fmt", "--all", "--check"],
        &[
            "clippy",
            "--workspace",
            "--all-targets",
            "--",
            "-D",
            "warnings",
        ],
        &[
            "clippy",
            "-p",
            "plantlab-firmware",
            "--target",
            MCU_TARGET,
            "--bins",
            "--",
            "-D",
            "warnings",
        ],
        &[
            "build",
            "--release",
            "-p",
            "plantlab-firmware",
            "--target",
            MCU_TARGET,
            "--bins",
        ],
        // The NUCLEO-F446RE board binary (built, not flashed: no board in CI).
        &[
            "clippy",
            "-p",
            "plantlab-fw-nucleo",
            "--target",
            MCU_TARGET,
            "--",
            "-D",
            "warnings",
        ],
        &[
            "build",
            "--release",
            "-p",
            "plantlab-fw-nucleo",
            "--target",
            MCU_TARGET,
        ],
        // The simulator without the in-process firmware (TCP and serial transports only).
        &["build", "-p", "plantlab-hil", "--no-default-features"],
        // The firmware's host build prints its settings schema.
        &[
            "run",
            "--quiet",
            "-p",
            "plantlab-firmware",
            "--bin",
            "plantlab-fw-qemu",
        ],
        &["run", "--quiet", "-p", "plantlab-fw-nucleo"],
        &["test", "--workspace", "--", "--include-ignored"],
    ];
    steps.iter().try_for_each(|args| run_cargo(args))
}
