//! plantlab controller firmware for the NUCLEO-F446RE board (STM32F446RE, Cortex-M4F at
//! 168 MHz).
//!
//! Speaks the plantlab protocol ([`plantlab_firmware::app::run`], every control law) on USART2
//! (PA2/PA3, 115 200 Bd, 8N1), which the board's ST-Link offers as its virtual COM port; the
//! step cost in Actuate frames is in DWT cycles of the 168 MHz core clock. Logs with defmt over
//! RTT; a panic is reported the same way (panic-probe).
//!
//! Flash and run (from this folder; its `.cargo/config.toml` makes probe-rs the runner):
//! `cargo run --release --target thumbv7em-none-eabihf`, then talk to it with
//! `plantlab demo --port /dev/ttyACM0`.
//!
//! Built for the host, it only prints the protocol facts it was built with.
#![cfg_attr(target_os = "none", no_std, no_main)]

/// Build name sent in Hello.
const BUILD: &str = concat!("plantlab-fw-nucleo ", env!("CARGO_PKG_VERSION"));

// Hello carries the build name in a `heapless::String<32>`.
const _: () = assert!(BUILD.len() <= 32, "build name longer than Hello's 32 bytes");

/// Core clock, Hz.
const SYSCLK_HZ: u32 = 168_000_000;

/// Baud rate of the virtual COM port.
const BAUD: u32 = 115_200;

#[cfg(target_os = "none")]
mod mcu {
    use super::{BAUD, BUILD, SYSCLK_HZ};
    use cortex_m::peripheral::DWT;
    use cortex_m_rt::entry;
    use defmt_rtt as _;
    use panic_probe as _;
    use plantlab_firmware::app::{self, App, CycleCounter, MillisClock};
    use stm32f4xx_hal::pac::{self, USART2};
    use stm32f4xx_hal::prelude::*;
    use stm32f4xx_hal::serial::{Config, Serial};

    /// The DWT cycle counter of the core clock.
    struct Cycles;

    impl CycleCounter for Cycles {
        fn now(&mut self) -> u32 {
            DWT::cycle_count()
        }
        fn since(&mut self, start: u32) -> u32 {
            DWT::cycle_count().wrapping_sub(start)
        }
        fn clock_hz(&self) -> u32 {
            SYSCLK_HZ
        }
    }

    /// Milliseconds from the cycle counter, accumulated so that its 25 s wrap does not show
    /// (the main loop reads it far more often).
    struct Millis {
        last: u32,
        cycles: u64,
    }

    impl MillisClock for Millis {
        fn now_ms(&mut self) -> u32 {
            let now = DWT::cycle_count();
            self.cycles += u64::from(now.wrapping_sub(self.last));
            self.last = now;
            (self.cycles / u64::from(SYSCLK_HZ / 1000)) as u32
        }
    }

    /// USART2 as an `embedded_io` port: a received byte is held until read.
    struct VirtualComPort {
        serial: Serial<USART2, u8>,
        pending: Option<u8>,
    }

    impl embedded_io::ErrorType for VirtualComPort {
        type Error = stm32f4xx_hal::serial::Error;
    }

    impl embedded_io::ReadReady for VirtualComPort {
        fn read_ready(&mut self) -> Result<bool, Self::Error> {
            if self.pending.is_none() {
                match embedded_hal_nb::serial::Read::read(&mut self.serial) {
                    Ok(byte) => self.pending = Some(byte),
                    Err(nb::Error::WouldBlock) => {}
                    // A framing or overrun error loses that byte: the decoder counts the frame.
                    Err(nb::Error::Other(e)) => defmt::warn!("USART2: {}", defmt::Debug2Format(&e)),
                }
            }
            Ok(self.pending.is_some())
        }
    }

    impl embedded_io::Read for VirtualComPort {
        fn read(&mut self, buf: &mut [u8]) -> Result<usize, Self::Error> {
            let Some(slot) = buf.first_mut() else {
                return Ok(0);
            };
            loop {
                if let Some(byte) = self.pending.take() {
                    *slot = byte;
                    return Ok(1);
                }
                embedded_io::ReadReady::read_ready(self)?;
            }
        }
    }

    impl embedded_io::Write for VirtualComPort {
        fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
            embedded_io::Write::write(&mut self.serial, buf)
        }
        fn flush(&mut self) -> Result<(), Self::Error> {
            embedded_io::Write::flush(&mut self.serial)
        }
    }

    #[entry]
    fn main() -> ! {
        let (Some(dp), Some(mut core)) = (pac::Peripherals::take(), cortex_m::Peripherals::take())
        else {
            defmt::panic!("peripherals taken twice")
        };
        // The ST-Link's 8 MHz clock output drives HSE (bypass).
        let clocks = dp
            .RCC
            .constrain()
            .cfgr
            .use_hse(8.MHz())
            .bypass_hse_oscillator()
            .sysclk(SYSCLK_HZ.Hz())
            .freeze();
        core.DCB.enable_trace();
        core.DWT.enable_cycle_counter();
        let gpioa = dp.GPIOA.split();
        let config = Config::default().baudrate(BAUD.bps());
        let serial = match dp.USART2.serial((gpioa.pa2, gpioa.pa3), config, &clocks) {
            Ok(serial) => serial,
            Err(_) => defmt::panic!("USART2 rejects {} Bd", BAUD),
        };
        defmt::info!(
            "{=str}: sysclk {} Hz, USART2 {} Bd",
            BUILD,
            clocks.sysclk().raw(),
            BAUD
        );
        let mut port = VirtualComPort {
            serial,
            pending: None,
        };
        let mut clock = Millis {
            last: DWT::cycle_count(),
            cycles: 0,
        };
        let mut app = App::new(BUILD, Cycles);
        let error = app::run(&mut app, &mut port, &mut clock);
        defmt::panic!("serial error: {}", defmt::Debug2Format(&error))
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    use plantlab_shared::{PROTOCOL_VERSION, SCHEMA_HASH};
    println!("{BUILD}: firmware for the NUCLEO-F446RE (build for thumbv7em-none-eabihf to flash)");
    println!("core clock: {SYSCLK_HZ} Hz (step cost in DWT cycles)");
    println!("virtual COM port: USART2 PA2/PA3, {BAUD} Bd");
    println!("protocol version: {PROTOCOL_VERSION}");
    println!("schema hash: {SCHEMA_HASH:#010x}");
}
