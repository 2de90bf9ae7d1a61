//! Tiny ONNX models written by hand (protobuf wire format), for testing the detector's decoding
//! of each output layout without a trained network: the graph takes an image input and returns
//! a constant output tensor. Field numbers are those of onnx.proto (ONNX 1.x).

/// Protobuf varint.
fn varint(mut v: u64, out: &mut Vec<u8>) {
    loop {
        let byte = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

fn field_varint(field: u32, v: u64, out: &mut Vec<u8>) {
    varint((field as u64) << 3, out);
    varint(v, out);
}

fn field_bytes(field: u32, bytes: &[u8], out: &mut Vec<u8>) {
    varint(((field as u64) << 3) | 2, out);
    varint(bytes.len() as u64, out);
    out.extend_from_slice(bytes);
}

/// A tensor dimension: fixed size, or symbolic (dynamic).
pub enum Dim {
    Fixed(i64),
    Param(&'static str),
}

/// ValueInfoProto of a float tensor.
fn value_info(name: &str, dims: &[Dim]) -> Vec<u8> {
    let mut shape = Vec::new();
    for d in dims {
        let mut dim = Vec::new();
        match d {
            Dim::Fixed(v) => field_varint(1, *v as u64, &mut dim),
            Dim::Param(p) => field_bytes(2, p.as_bytes(), &mut dim),
        }
        field_bytes(1, &dim, &mut shape);
    }
    let mut tensor_type = Vec::new();
    field_varint(1, 1, &mut tensor_type); // elem_type FLOAT
    field_bytes(2, &shape, &mut tensor_type);
    let mut type_proto = Vec::new();
    field_bytes(1, &tensor_type, &mut type_proto);
    let mut vi = Vec::new();
    field_bytes(1, name.as_bytes(), &mut vi);
    field_bytes(2, &type_proto, &mut vi);
    vi
}

/// A model whose output `output0` (shape `out_dims`, row-major `values`) is a constant, with an
/// input `images` of `in_dims`, and `metadata` key-value pairs.
pub fn constant_output_model(
    in_dims: &[Dim],
    out_dims: &[i64],
    values: &[f32],
    metadata: &[(&str, &str)],
) -> Vec<u8> {
    assert_eq!(out_dims.iter().product::<i64>() as usize, values.len());
    // TensorProto: dims (1), data_type (2) = FLOAT, raw_data (9).
    let mut tensor = Vec::new();
    for &d in out_dims {
        field_varint(1, d as u64, &mut tensor);
    }
    field_varint(2, 1, &mut tensor);
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    field_bytes(9, &raw, &mut tensor);
    // AttributeProto: name (1), t (5), type (20) = TENSOR (4).
    let mut attr = Vec::new();
    field_bytes(1, b"value", &mut attr);
    field_bytes(5, &tensor, &mut attr);
    field_varint(20, 4, &mut attr);
    // NodeProto: output (2), name (3), op_type (4), attribute (5).
    let mut node = Vec::new();
    field_bytes(2, b"output0", &mut node);
    field_bytes(3, b"constant", &mut node);
    field_bytes(4, b"Constant", &mut node);
    field_bytes(5, &attr, &mut node);
    // GraphProto: node (1), name (2), input (11), output (12).
    let mut graph = Vec::new();
    field_bytes(1, &node, &mut graph);
    field_bytes(2, b"test_graph", &mut graph);
    field_bytes(11, &value_info("images", in_dims), &mut graph);
    let out: Vec<Dim> = out_dims.iter().map(|&d| Dim::Fixed(d)).collect();
    field_bytes(12, &value_info("output0", &out), &mut graph);
    // ModelProto: ir_version (1), producer_name (2), graph (7), opset_import (8),
    // metadata_props (14).
    let mut model = Vec::new();
    field_varint(1, 8, &mut model);
    field_bytes(2, b"stereograsp-tests", &mut model);
    field_bytes(7, &graph, &mut model);
    let mut opset = Vec::new();
    field_bytes(1, b"", &mut opset);
    field_varint(2, 17, &mut opset);
    field_bytes(8, &opset, &mut model);
    for (k, v) in metadata {
        let mut entry = Vec::new();
        field_bytes(1, k.as_bytes(), &mut entry);
        field_bytes(2, v.as_bytes(), &mut entry);
        field_bytes(14, &entry, &mut model);
    }
    model
}
