//! Compiles the versioned `.proto` files under `proto/` with protox (no system `protoc`)
//! and generates the Rust types with prost. The encoded `FileDescriptorSet` is kept in
//! `OUT_DIR/descriptors.bin` so the schemas can be embedded in MCAP files and served
//! over Zenoh.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = [
        "vinescan/v1/common.proto",
        "vinescan/v1/acoustic.proto",
        "vinescan/v1/depth.proto",
        "vinescan/v1/env.proto",
        "vinescan/v1/scan.proto",
        "foxglove/Vector3.proto",
        "foxglove/Quaternion.proto",
        "foxglove/FrameTransform.proto",
        "foxglove/RawImage.proto",
        "foxglove/CameraCalibration.proto",
        "foxglove/LogLevel.proto",
        "foxglove/Log.proto",
        "foxglove/Pose.proto",
        "foxglove/Color.proto",
        "foxglove/Point3.proto",
        "foxglove/KeyValuePair.proto",
        "foxglove/PackedElementField.proto",
        "foxglove/PointCloud.proto",
        "foxglove/ArrowPrimitive.proto",
        "foxglove/CubePrimitive.proto",
        "foxglove/SpherePrimitive.proto",
        "foxglove/CylinderPrimitive.proto",
        "foxglove/LinePrimitive.proto",
        "foxglove/TriangleListPrimitive.proto",
        "foxglove/TextPrimitive.proto",
        "foxglove/ModelPrimitive.proto",
        "foxglove/SceneEntityDeletion.proto",
        "foxglove/SceneEntity.proto",
        "foxglove/SceneUpdate.proto",
    ];
    println!("cargo:rerun-if-changed=proto");
    let fds = protox::Compiler::new(["proto"])?
        .include_imports(true)
        .include_source_info(false)
        .open_files(files)?
        .file_descriptor_set();
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("descriptors.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    prost_build::Config::new()
        .enable_type_names()
        .bytes(["."])
        .compile_fds(fds)?;
    Ok(())
}
