//! `evoadapt-proto`: the `evoadapt.v1` gRPC API, generated from `proto/evoadapt/v1/*.proto` at build time
//! with protox (no `protoc` needed).
//!
//! This crate is the one boundary between evoadapt processes. It holds wire types and service stubs only:
//! it must never contain domain logic, and conversions between these types and domain types live in the
//! coordinator's `convert` module.

#![allow(missing_docs)] // Generated code documents itself from the .proto comments.

/// The `evoadapt.v1` package.
pub mod v1 {
    tonic::include_proto!("evoadapt.v1");
}

/// The encoded file descriptor set of every `evoadapt.v1` file, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/evoadapt_descriptor.bin"));

/// Version of the wire protocol. Workers and coordinators of different protocol versions refuse each other.
pub const PROTOCOL_VERSION: &str = "evoadapt.v1/1";
