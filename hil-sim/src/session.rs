//! A session with one firmware: which one (in-process, QEMU, TCP, serial), opened, handshaken,
//! and able to run experiments one after another (each one re-configures the law, which starts
//! it from its initial state).

use crate::link::Link;
use crate::plant::Plant;
use crate::qemu::{self, Qemu, QemuOptions};
use crate::runner::{run_lockstep_paced, Pacing, RunOptions, RunStats, Sample};
#[cfg(feature = "in-process")]
use crate::transport::InProcess;
use crate::transport::{
    Corrupting, FaultLog, FaultRates, LinkError, SerialTransport, TcpTransport, Transport,
};
use plantlab_shared::{Configure, ControllerConfig, Hello, LinkConfig};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Where the firmware runs.
#[derive(Debug, Clone, PartialEq)]
pub enum FirmwareChoice {
    /// The firmware library linked into this process (plantlab-hil feature `in-process`).
    InProcess,
    /// The MCU binary under QEMU mps2-an386, started by us; `elf` overrides the built image.
    Qemu {
        /// An ELF to run instead of building `plantlab-fw-qemu`.
        elf: Option<PathBuf>,
    },
    /// A QEMU (or other peer) already listening on a TCP address.
    Tcp {
        /// `HOST:PORT`.
        addr: String,
    },
    /// A real board (or QEMU `-serial pty`) on a serial port.
    Serial {
        /// Port path, e.g. `/dev/ttyACM0`.
        port: String,
        /// Baud rate.
        baud: u32,
    },
}

impl FirmwareChoice {
    /// Parse `inproc`, `qemu`, `tcp:HOST:PORT`, or a serial device path.
    pub fn parse(text: &str, baud: u32) -> Self {
        match text {
            "inproc" => FirmwareChoice::InProcess,
            "qemu" => FirmwareChoice::Qemu { elf: None },
            t => match t.strip_prefix("tcp:") {
                Some(addr) => FirmwareChoice::Tcp {
                    addr: addr.to_string(),
                },
                None => FirmwareChoice::Serial {
                    port: t.to_string(),
                    baud,
                },
            },
        }
    }

    /// Link supervision for this firmware. Under QEMU `-icount` a busy-polling firmware's clock
    /// runs 2–4× faster than wall time, so its timeout is set long enough that host-side
    /// scheduling stalls do not trip the failsafe.
    pub fn link_config(&self) -> LinkConfig {
        match self {
            FirmwareChoice::Qemu { .. } | FirmwareChoice::Tcp { .. } => LinkConfig {
                timeout_ms: 5_000,
                ..LinkConfig::default()
            },
            _ => LinkConfig::default(),
        }
    }

    /// Response timeout suited to the transport: emulated and real links are slower, and QEMU
    /// shares the host's cores with everything else running, so it gets the most slack.
    pub fn response_timeout(&self) -> Duration {
        match self {
            FirmwareChoice::InProcess => Duration::ZERO,
            FirmwareChoice::Qemu { .. } | FirmwareChoice::Tcp { .. } => Duration::from_secs(2),
            _ => Duration::from_millis(500),
        }
    }
}

/// An open, handshaken firmware.
pub struct Session {
    link: Link<Box<dyn Transport>>,
    hello: Hello,
    /// The QEMU process, kept alive with the session.
    qemu: Option<Qemu>,
    choice: FirmwareChoice,
}

impl Session {
    /// Open the firmware `choice` and exchange Hello.
    pub fn open(choice: &FirmwareChoice) -> Result<Self, LinkError> {
        Self::open_with(choice, |t| t)
    }

    /// Open the firmware `choice` with faults injected on the frames sent to it (`sent`) and
    /// received from it (`received`), drawn from stream `seed`; the handshake and the first
    /// configuration pass clean. Returns the session and the shared log of what was injected.
    pub fn open_with_faults(
        choice: &FirmwareChoice,
        sent: FaultRates,
        received: FaultRates,
        seed: u64,
    ) -> Result<(Self, Arc<Mutex<FaultLog>>), LinkError> {
        let mut log = None;
        let session = Self::open_with(choice, |t| {
            let mut faulty = Corrupting::with_faults(t, sent, received, seed);
            // Hello and Configure.
            faulty.quiet_sends = 2;
            log = Some(faulty.log_handle());
            Box::new(faulty)
        })?;
        Ok((session, log.unwrap_or_default()))
    }

    fn open_with(
        choice: &FirmwareChoice,
        wrap: impl FnOnce(Box<dyn Transport>) -> Box<dyn Transport>,
    ) -> Result<Self, LinkError> {
        let mut qemu_process = None;
        let transport: Box<dyn Transport> = match choice {
            #[cfg(feature = "in-process")]
            FirmwareChoice::InProcess => Box::new(InProcess::new()),
            #[cfg(not(feature = "in-process"))]
            FirmwareChoice::InProcess => {
                return Err(LinkError::Firmware(
                    "this build has no in-process firmware (plantlab-hil feature `in-process`)"
                        .into(),
                ))
            }
            FirmwareChoice::Qemu { elf } => {
                let elf = match elf {
                    Some(e) => e.clone(),
                    None => qemu::build_firmware(qemu::FIRMWARE_BIN)?,
                };
                let mut q = Qemu::launch(&elf, &QemuOptions::default())?;
                let t = q
                    .take_transport()
                    .ok_or_else(|| LinkError::Firmware("QEMU transport already taken".into()))?;
                qemu_process = Some(q);
                Box::new(t)
            }
            FirmwareChoice::Tcp { addr } => {
                Box::new(TcpTransport::connect(addr, Duration::from_secs(10))?)
            }
            FirmwareChoice::Serial { port, baud } => Box::new(SerialTransport::open(port, *baud)?),
        };
        let mut link = Link::new(wrap(transport));
        let hello = link.handshake(Duration::from_secs(10))?;
        Ok(Self {
            link,
            hello,
            qemu: qemu_process,
            choice: choice.clone(),
        })
    }

    /// The firmware's Hello.
    pub fn hello(&self) -> &Hello {
        &self.hello
    }

    /// `-icount shift` when the firmware runs under QEMU started by this session.
    pub fn icount_shift(&self) -> Option<u32> {
        self.qemu.as_ref().and_then(|q| q.icount_shift)
    }

    /// E.g. `plantlab-fw-qemu 0.1.0 over tcp 127.0.0.1:40123`.
    pub fn describe(&self) -> String {
        format!("{} over {}", self.hello.build, self.link.describe())
    }

    /// The framed link (for tests and benchmarks that talk frames directly).
    pub fn link_mut(&mut self) -> &mut Link<Box<dyn Transport>> {
        &mut self.link
    }

    /// Configure `controller` (link supervision of [`FirmwareChoice::link_config`]) and run one
    /// experiment.
    pub fn run(
        &mut self,
        controller: &ControllerConfig,
        plant: &mut dyn Plant,
        reference: &dyn Fn(f64, &mut [f64]),
        opts: &RunOptions,
        record: impl FnMut(&Sample),
    ) -> Result<RunStats, LinkError> {
        self.run_paced(
            controller,
            plant,
            reference,
            opts,
            Pacing::AsFastAsPossible,
            record,
        )
    }

    /// [`Session::run`] with a choice of pacing.
    pub fn run_paced(
        &mut self,
        controller: &ControllerConfig,
        plant: &mut dyn Plant,
        reference: &dyn Fn(f64, &mut [f64]),
        opts: &RunOptions,
        pacing: Pacing,
        record: impl FnMut(&Sample),
    ) -> Result<RunStats, LinkError> {
        let cfg = Configure {
            link: self.choice.link_config(),
            controller: controller.clone(),
        };
        self.link.configure(&cfg, Duration::from_secs(5))?;
        run_lockstep_paced(&mut self.link, plant, reference, opts, pacing, record)
    }
}
