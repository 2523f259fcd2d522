//! Linker script for the MCU binaries: when building for a bare-metal target, put `memory.x`
//! (QEMU mps2-an386) where cortex-m-rt's `link.x` finds it. Host builds need nothing.

include!("memory_x.rs");

fn main() {
    println!("cargo:rerun-if-changed=memory_x.rs");
    link_memory_x(&[]);
}
