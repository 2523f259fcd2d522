//! Linker script for the MCU binaries: when building for a bare-metal target, put `memory.x`
//! (QEMU mps2-an386) where cortex-m-rt's `link.x` finds it. Host builds need nothing.

use std::env;
use std::fs;
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");
    if env::var("CARGO_CFG_TARGET_OS").as_deref() != Ok("none") {
        return;
    }
    let out = match env::var_os("OUT_DIR") {
        Some(dir) => PathBuf::from(dir),
        None => {
            println!("cargo:warning=OUT_DIR not set; memory.x not copied");
            return;
        }
    };
    if let Err(e) = fs::copy("memory.x", out.join("memory.x")) {
        println!("cargo:warning=copying memory.x to {}: {e}", out.display());
        std::process::exit(1);
    }
    // For this package's binaries only: a board binary depending on this library brings its own.
    println!("cargo:rustc-link-arg-bins=-L{}", out.display());
}
