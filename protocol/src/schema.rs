//! The compiled schemas: the `FileDescriptorSet` of every `.proto` under
//! `protocol/proto/`, and minimal per-message sets for MCAP channels and Zenoh clients.

use prost::Message;
use prost_types::{FileDescriptorProto, FileDescriptorSet};
use std::collections::BTreeSet;
use std::sync::OnceLock;

/// The encoded `FileDescriptorSet` of every schema (with `google/protobuf/timestamp.proto`).
pub const DESCRIPTOR_SET_BYTES: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/descriptors.bin"));

/// MCAP schema encoding of these schemas.
pub const SCHEMA_ENCODING: &str = "protobuf";
/// MCAP message encoding of these messages.
pub const MESSAGE_ENCODING: &str = "protobuf";

/// A schema was asked for that is not compiled in.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("no schema named `{0}` is compiled into vinescan")]
pub struct UnknownSchema(pub String);

/// The decoded descriptor set.
///
/// # Panics
/// Never in practice: the bytes are produced by this crate's build script; a decode
/// failure would mean a corrupt build and panics with that message.
pub fn descriptor_set() -> &'static FileDescriptorSet {
    static SET: OnceLock<FileDescriptorSet> = OnceLock::new();
    SET.get_or_init(|| {
        FileDescriptorSet::decode(DESCRIPTOR_SET_BYTES)
            .expect("descriptor set written by build.rs decodes")
    })
}

/// Full names (`package.Message`) of every message in the set.
pub fn message_names() -> Vec<String> {
    descriptor_set()
        .file
        .iter()
        .flat_map(|f| {
            let pkg = f.package().to_owned();
            f.message_type
                .iter()
                .map(move |m| format!("{pkg}.{}", m.name()))
        })
        .collect()
}

fn file_defining(full_name: &str) -> Option<&'static FileDescriptorProto> {
    descriptor_set().file.iter().find(|f| {
        f.message_type
            .iter()
            .any(|m| format!("{}.{}", f.package(), m.name()) == full_name)
    })
}

/// A minimal encoded `FileDescriptorSet` for one message: the file defining it and its
/// transitive imports, dependencies first (what MCAP's protobuf profile expects).
pub fn descriptor_set_for(full_name: &str) -> Result<Vec<u8>, UnknownSchema> {
    let root = file_defining(full_name).ok_or_else(|| UnknownSchema(full_name.to_owned()))?;
    let mut ordered: Vec<FileDescriptorProto> = Vec::new();
    let mut seen = BTreeSet::new();
    collect_with_deps(root, &mut seen, &mut ordered);
    Ok(FileDescriptorSet { file: ordered }.encode_to_vec())
}

fn collect_with_deps(
    file: &'static FileDescriptorProto,
    seen: &mut BTreeSet<String>,
    out: &mut Vec<FileDescriptorProto>,
) {
    if !seen.insert(file.name().to_owned()) {
        return;
    }
    for dep in &file.dependency {
        if let Some(d) = descriptor_set().file.iter().find(|f| f.name() == dep) {
            collect_with_deps(d, seen, out);
        }
    }
    out.push(file.clone());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics::ALL_STREAMS;

    #[test]
    fn every_stream_schema_is_compiled_in() {
        let names = message_names();
        for s in ALL_STREAMS {
            assert!(names.iter().any(|n| n == s.schema), "{} missing", s.schema);
        }
    }

    #[test]
    fn per_message_set_carries_its_imports_first() {
        let bytes = descriptor_set_for("vinescan.v1.AcousticRecording").unwrap();
        let set = FileDescriptorSet::decode(bytes.as_slice()).unwrap();
        let names: Vec<_> = set.file.iter().map(|f| f.name().to_owned()).collect();
        let pos = |n: &str| names.iter().position(|x| x == n).unwrap();
        assert!(pos("google/protobuf/timestamp.proto") < pos("vinescan/v1/acoustic.proto"));
        assert!(pos("vinescan/v1/common.proto") < pos("vinescan/v1/acoustic.proto"));
        assert!(!names.iter().any(|n| n.starts_with("foxglove/")));
    }

    /// A stream's schema and channel go into the chunk of its first message: they must
    /// never fill a chunk of the smallest allowed size on their own.
    #[test]
    fn every_schema_is_far_smaller_than_the_smallest_chunk() {
        for s in ALL_STREAMS {
            let n = descriptor_set_for(s.schema).unwrap().len() as u64;
            assert!(
                n < crate::config::recording::MIN_CHUNK_BYTES / 4,
                "{}: {n}",
                s.schema
            );
        }
    }

    #[test]
    fn unknown_schema_is_an_error() {
        assert_eq!(
            descriptor_set_for("vinescan.v1.Nope"),
            Err(UnknownSchema("vinescan.v1.Nope".into()))
        );
    }
}
