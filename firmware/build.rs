//! Linker script for the MCU binaries: when building for a bare-metal target, put `memory.x`
//! (QEMU mps2-an386) where cortex-m-rt's `link.x` finds it. Host builds need nothing.

include!("memory_x.rs");

fn main() {
    println!("cargo:rerun-if-changed=memory_x.rs");
    link_memory_x(&[]);
    // cortex-m-rt's `device` feature makes `link.x` include a `device.x` of interrupt handler
    // names; the binaries here name none (their table holds no handler, see `mps2.rs`).
    if let Some(out) = std::env::var_os("OUT_DIR") {
        if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("none") {
            let path = std::path::Path::new(&out).join("device.x");
            if let Err(e) = std::fs::write(&path, "/* no interrupt handlers */\n") {
                println!("cargo:warning=writing {}: {e}", path.display());
                std::process::exit(1);
            }
        }
    }
}
