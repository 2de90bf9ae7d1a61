//! Helpers shared by integration tests.
#![allow(dead_code)]

pub mod onnx_graph;
