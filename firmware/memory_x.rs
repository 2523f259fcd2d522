// Shared by the build scripts of the MCU binaries (`include!`d): when building for a bare-metal
// target, put the package's `memory.x` where cortex-m-rt's `link.x` finds it, for the package's
// own binaries only (a board binary depending on the firmware library brings its own), with
// any further linker arguments. Host builds need nothing.

use std::env;
use std::fs;
use std::path::PathBuf;

fn link_memory_x(extra_link_args: &[&str]) {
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
    for arg in extra_link_args {
        println!("cargo:rustc-link-arg-bins={arg}");
    }
}
