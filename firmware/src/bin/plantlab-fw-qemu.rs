//! plantlab controller firmware for QEMU `-machine mps2-an386` (Cortex-M4F).
//!
//! Speaks the plantlab protocol on CMSDK UART0 ([`plantlab_firmware::app::run`]): Hello at boot,
//! then Configure / Sensor → Actuate in lockstep, with the step cost in SysTick cycles of the
//! 25 MHz core clock. A panic, a HardFault or a return of the main loop ends QEMU through
//! semihosting with a nonzero exit code.
//!
//! Run (the host listens on PORT):
//! `qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -nographic -monitor none
//! -serial tcp:127.0.0.1:PORT,nodelay=on -semihosting-config enable=on,target=native
//! -icount shift=6 -kernel plantlab-fw-qemu`
//!
//! Built for the host, it only prints the protocol facts it was built with.
#![cfg_attr(target_os = "none", no_std, no_main)]

/// Build name sent in Hello.
const BUILD: &str = concat!("plantlab-fw-qemu ", env!("CARGO_PKG_VERSION"));

// Hello carries the build name in a `heapless::String<32>`.
const _: () = assert!(BUILD.len() <= 32, "build name longer than Hello's 32 bytes");

#[cfg(target_os = "none")]
mod mcu {
    use cortex_m_rt::entry;
    use plantlab_firmware::app::{self, App};
    use plantlab_firmware::mps2::{exit_failure, SysTick, Uart0};

    #[entry]
    fn main() -> ! {
        let Some(core) = cortex_m::Peripherals::take() else {
            exit_failure()
        };
        let Some(mut uart) = Uart0::take() else {
            exit_failure()
        };
        let systick = SysTick::start(core.SYST);
        let mut clock = systick.millis_clock();
        let mut app = App::new(super::BUILD, systick.cycle_counter());
        // Returns only on a serial error, which this UART never reports.
        match app::run(&mut app, &mut uart, &mut clock) {}
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    use plantlab_shared::params::PiezoStageParams;
    use plantlab_shared::{Configure, ControllerConfig, LinkConfig, PROTOCOL_VERSION, SCHEMA_HASH};

    let configure = Configure {
        link: LinkConfig::default(),
        controller: ControllerConfig::PiezoStage(PiezoStageParams::seed1(true)),
    };
    println!(
        "{BUILD}: MCU firmware for QEMU mps2-an386 (build for thumbv7em-none-eabihf to run it)"
    );
    println!("protocol version: {PROTOCOL_VERSION}");
    println!("schema hash: {SCHEMA_HASH:#010x}");
    println!("default Configure: {configure:#?}");
}
