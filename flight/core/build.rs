//! Generates the EGM wire structs from `proto/egm.proto` in pure Rust:
//! `protox` parses and checks the schema into a `FileDescriptorSet`, and
//! `prost-build` turns that into Rust code in `OUT_DIR/abb.egm.rs`. No
//! `protoc` binary is needed, so the build works on any machine with cargo.

use std::error::Error;

const PROTO: &str = "proto/egm.proto";

fn main() -> Result<(), Box<dyn Error>> {
    println!("cargo:rerun-if-changed={PROTO}");
    println!("cargo:rerun-if-changed=build.rs");

    // protox errors carry file/line spans; render them readably rather than
    // as a debug dump.
    let fds = protox::compile([PROTO], ["proto"]).map_err(|e| format!("{PROTO}: {e}"))?;

    prost_build::Config::new()
        // Nothing in the schema needs ordered maps or `Bytes`; keep the
        // generated code plain `Vec`s and `Option`s.
        .compile_fds(fds)?;
    Ok(())
}
