//! Compiles the `.proto` files with protox (pure Rust), so building needs no `protoc` on the machine.
use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = ["proto/evoadapt/v1/worker.proto", "proto/evoadapt/v1/campaign.proto"];
    for file in files {
        println!("cargo:rerun-if-changed={file}");
    }
    println!("cargo:rerun-if-changed=proto/evoadapt/v1/common.proto");
    let fds = protox::compile(files, ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("evoadapt_descriptor.bin"), fds.encode_to_vec())?;
    tonic_prost_build::configure().compile_fds(fds)?;
    Ok(())
}
