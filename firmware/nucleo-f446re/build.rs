//! Linker scripts of the board binary: when building for a bare-metal target, put `memory.x`
//! (STM32F446RE) where cortex-m-rt's `link.x` finds it, and add defmt's `defmt.x`. Host builds
//! need nothing.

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
    println!("cargo:rustc-link-arg-bins=-L{}", out.display());
    println!("cargo:rustc-link-arg-bins=-Tdefmt.x");
}
