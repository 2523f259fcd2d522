//! The MCU firmware under QEMU (`mps2-an386`, Cortex-M4F): building the image, launching QEMU
//! with its UART0 wired to a TCP socket this process listens on, and reading the image's size.
//!
//! Step cost: QEMU runs with `-icount shift=N`, so every instruction takes exactly 2^N ns of
//! virtual time, and the firmware's SysTick (on the core clock its Hello names, 25 MHz on
//! mps2-an386: 40 ns a tick) counts `2^N / 40` ticks per instruction:
//! instructions = ticks × 40 / 2^N, deterministically.

use crate::transport::{LinkError, TcpTransport};
use std::io::Read;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Rust target of the MCU binaries.
pub const MCU_TARGET: &str = "thumbv7em-none-eabihf";
/// The controller firmware binary.
pub const FIRMWARE_BIN: &str = "plantlab-fw-qemu";
/// The raw byte-echo firmware binary (transport ceiling).
pub const ECHO_BIN: &str = "plantlab-fw-echo";
/// `-icount shift` the launcher uses: 64 ns of virtual time per instruction.
pub const ICOUNT_SHIFT: u32 = 6;

/// Instructions executed for `ticks` of a `clock_hz` cost clock under `-icount shift=shift`.
pub fn ticks_to_instructions(ticks: u32, clock_hz: u32, shift: u32) -> f64 {
    ticks as f64 * (1e9 / f64::from(clock_hz.max(1))) / f64::from(1u32 << shift)
}

/// The workspace root (where `Cargo.toml` and `target/` are).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Build (if needed) the MCU binary `bin` in release mode and return the ELF's path.
/// Cargo makes this a no-op when the image is up to date, so it is never stale.
pub fn build_firmware(bin: &str) -> Result<PathBuf, LinkError> {
    let root = workspace_root();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let output = Command::new(&cargo)
        .current_dir(&root)
        .args(["build", "--release", "--quiet", "-p", "plantlab-firmware"])
        .args(["--target", MCU_TARGET, "--bin", bin])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .map_err(|e| LinkError::Firmware(format!("cannot run `{cargo} build`: {e}")))?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let hint = if stderr.contains("target may not be installed")
            || stderr.contains("can't find crate for `core`")
        {
            format!("the Rust target is missing: run `rustup target add {MCU_TARGET}`\n")
        } else {
            String::new()
        };
        return Err(LinkError::Firmware(format!(
            "building {bin} for {MCU_TARGET} failed\n{hint}{stderr}"
        )));
    }
    let target_dir = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    let elf = target_dir.join(MCU_TARGET).join("release").join(bin);
    if elf.exists() {
        Ok(elf)
    } else {
        Err(LinkError::Firmware(format!(
            "built {bin} but {} does not exist",
            elf.display()
        )))
    }
}

/// How to start QEMU.
#[derive(Debug, Clone)]
pub struct QemuOptions {
    /// The QEMU executable (default `qemu-system-arm`, or `$PLANTLAB_QEMU`).
    pub program: PathBuf,
    /// `-icount shift` value; `None` runs without instruction counting.
    pub icount_shift: Option<u32>,
    /// How long to wait for the firmware to connect.
    pub connect_timeout: Duration,
}

impl Default for QemuOptions {
    fn default() -> Self {
        Self {
            program: std::env::var_os("PLANTLAB_QEMU")
                .map(PathBuf::from)
                .unwrap_or_else(|| PathBuf::from("qemu-system-arm")),
            icount_shift: Some(ICOUNT_SHIFT),
            connect_timeout: Duration::from_secs(20),
        }
    }
}

/// A running QEMU with the firmware's UART0 connected; killed on drop.
pub struct Qemu {
    child: Child,
    /// The UART0 byte stream, until taken.
    transport: Option<TcpTransport>,
    /// The `-icount shift` in use.
    pub icount_shift: Option<u32>,
}

impl Qemu {
    /// Start `elf` in QEMU mps2-an386; QEMU connects its UART0 to a socket we listen on.
    pub fn launch(elf: &Path, opts: &QemuOptions) -> Result<Self, LinkError> {
        let io = |what: &str| {
            let what = what.to_string();
            move |error| LinkError::Io { what, error }
        };
        let listener = TcpListener::bind("127.0.0.1:0").map_err(io("bind a local TCP port"))?;
        let port = listener
            .local_addr()
            .map_err(io("read the local TCP port"))?
            .port();
        let mut cmd = Command::new(&opts.program);
        cmd.args(["-machine", "mps2-an386", "-cpu", "cortex-m4"])
            .args(["-display", "none", "-monitor", "none"])
            .args(["-serial", &format!("tcp:127.0.0.1:{port},nodelay=on")])
            .args(["-semihosting-config", "enable=on,target=native"]);
        if let Some(shift) = opts.icount_shift {
            cmd.args(["-icount", &format!("shift={shift}")]);
        }
        cmd.arg("-kernel")
            .arg(elf)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let mut child = cmd.spawn().map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                LinkError::QemuMissing {
                    program: opts.program.display().to_string(),
                }
            } else {
                LinkError::Io {
                    what: format!("cannot start {}", opts.program.display()),
                    error: e,
                }
            }
        })?;
        listener
            .set_nonblocking(true)
            .map_err(io("set the listener non-blocking"))?;
        let deadline = Instant::now() + opts.connect_timeout;
        loop {
            match listener.accept() {
                Ok((stream, _)) => {
                    let _ = stream.set_nonblocking(false);
                    return Ok(Self {
                        transport: Some(TcpTransport::from_stream(stream)?),
                        child,
                        icount_shift: opts.icount_shift,
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => return Err(io("accept the QEMU connection")(e)),
            }
            if let Ok(Some(status)) = child.try_wait() {
                let mut stderr = String::new();
                if let Some(mut s) = child.stderr.take() {
                    let _ = s.read_to_string(&mut stderr);
                }
                return Err(LinkError::QemuExited {
                    status: status.to_string(),
                    stderr: stderr.trim().to_string(),
                });
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                return Err(LinkError::Timeout {
                    what: "connection",
                    waited: opts.connect_timeout,
                    transport: format!("QEMU tcp 127.0.0.1:{port}"),
                });
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Take the UART0 transport (once).
    pub fn take_transport(&mut self) -> Option<TcpTransport> {
        self.transport.take()
    }
}

impl Drop for Qemu {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Flash and static RAM of an MCU image, in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageSize {
    /// Bytes stored in flash: vector table, code, read-only data and the initial `.data`.
    pub flash: u64,
    /// Bytes of static RAM: `.data`, `.bss` and `.uninit` (the stack comes on top).
    pub static_ram: u64,
}

/// Read the section sizes of an ELF image (what `size`/`cargo size` report).
pub fn image_size(elf: &Path) -> Result<ImageSize, LinkError> {
    use object::{Object, ObjectSection};
    let data = std::fs::read(elf).map_err(|error| LinkError::Io {
        what: format!("read {}", elf.display()),
        error,
    })?;
    let file = object::File::parse(&*data)
        .map_err(|e| LinkError::Firmware(format!("{} is not an ELF image: {e}", elf.display())))?;
    let mut size = ImageSize {
        flash: 0,
        static_ram: 0,
    };
    for section in file.sections() {
        let name = section.name().unwrap_or("");
        match name {
            ".vector_table" | ".text" | ".rodata" => size.flash += section.size(),
            ".data" => {
                size.flash += section.size();
                size.static_ram += section.size();
            }
            ".bss" | ".uninit" => size.static_ram += section.size(),
            _ => {}
        }
    }
    Ok(size)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_conversion_matches_icount() {
        // shift 6: 64 ns per instruction = 1.6 ticks of 40 ns.
        assert!((ticks_to_instructions(480, 25_000_000, 6) - 300.0).abs() < 1e-9);
        assert!((ticks_to_instructions(1, 25_000_000, 0) - 40.0).abs() < 1e-9);
    }

    #[test]
    fn missing_qemu_names_the_install_command() {
        let opts = QemuOptions {
            program: PathBuf::from("/nonexistent/qemu-system-arm"),
            ..QemuOptions::default()
        };
        let err = Qemu::launch(Path::new("/dev/null"), &opts)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("apt-get install qemu-system-arm"), "{err}");
        assert!(err.contains("/nonexistent/qemu-system-arm"), "{err}");
    }
}
