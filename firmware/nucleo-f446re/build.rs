//! Linker scripts of the board binary: when building for a bare-metal target, put `memory.x`
//! (STM32F446RE) where cortex-m-rt's `link.x` finds it, and add defmt's `defmt.x`. Host builds
//! need nothing.

include!("../memory_x.rs");

fn main() {
    println!("cargo:rerun-if-changed=../memory_x.rs");
    link_memory_x(&["-Tdefmt.x"]);
}
