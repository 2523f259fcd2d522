//! Raw byte echo for QEMU `-machine mps2-an386`: every byte received on CMSDK UART0 is written
//! back at once. Measures the round-trip ceiling of the serial transport the controller
//! firmware (`plantlab-fw-qemu`) runs over; it sends nothing of its own, not even a Hello.
//!
//! Built for the host, it only says that it is an MCU binary.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
mod mcu {
    use cortex_m_rt::entry;
    use embedded_io::{Read, Write};
    use plantlab_firmware::mps2::{exit_failure, Uart0};

    #[entry]
    fn main() -> ! {
        let Some(mut uart) = Uart0::take() else {
            exit_failure()
        };
        let mut buf = [0u8; 32];
        loop {
            let Ok(n) = uart.read(&mut buf);
            let Ok(()) = uart.write_all(buf.get(..n).unwrap_or(&[]));
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    println!(
        "plantlab-fw-echo {}: MCU-only binary (UART echo for QEMU mps2-an386); build it for \
         thumbv7em-none-eabihf",
        env!("CARGO_PKG_VERSION")
    );
}
