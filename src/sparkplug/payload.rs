//! The Sparkplug B payload (Eclipse Sparkplug 3.0, `org.eclipse.tahu.protobuf.Payload`) as prost
//! messages, written from the specification's schema so the build needs no `protoc`. Only the
//! fields filmcd writes or reads are declared; a decoder skips the others (protobuf ignores
//! unknown fields), so an NCMD carrying metadata or properties still decodes. Tags and types are
//! the schema's: a mistake here is what the interop test (tests/sparkplug_mqtt.rs, decoding with
//! the schema compiled by Google's protobuf) exists to catch.

/// `Payload`: tags 1–5 of the schema.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Payload {
    /// Time of sending, ms since the Unix epoch (UTC).
    #[prost(uint64, optional, tag = "1")]
    pub timestamp: Option<u64>,
    #[prost(message, repeated, tag = "2")]
    pub metrics: Vec<Metric>,
    /// 0–255, per edge node; absent in NDEATH.
    #[prost(uint64, optional, tag = "3")]
    pub seq: Option<u64>,
}

/// `Payload.Metric`: name (births), alias, timestamp, datatype, is_null and the scalar / bytes
/// members of its `value` oneof.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Metric {
    #[prost(string, optional, tag = "1")]
    pub name: Option<String>,
    #[prost(uint64, optional, tag = "2")]
    pub alias: Option<u64>,
    #[prost(uint64, optional, tag = "3")]
    pub timestamp: Option<u64>,
    #[prost(uint32, optional, tag = "4")]
    pub datatype: Option<u32>,
    #[prost(bool, optional, tag = "7")]
    pub is_null: Option<bool>,
    #[prost(oneof = "Value", tags = "10, 11, 12, 13, 14, 15, 16")]
    pub value: Option<Value>,
}

/// The members of `Metric.value` filmcd uses.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum Value {
    #[prost(uint32, tag = "10")]
    Int(u32),
    #[prost(uint64, tag = "11")]
    Long(u64),
    #[prost(float, tag = "12")]
    Float(f32),
    #[prost(double, tag = "13")]
    Double(f64),
    #[prost(bool, tag = "14")]
    Boolean(bool),
    #[prost(string, tag = "15")]
    String(String),
    /// Also every array type: little-endian packed values (strings: each NUL-terminated).
    #[prost(bytes = "vec", tag = "16")]
    Bytes(Vec<u8>),
}

/// The schema's `DataType` codes filmcd uses.
pub mod datatype {
    pub const UINT32: u32 = 7;
    pub const UINT64: u32 = 8;
    pub const DOUBLE: u32 = 10;
    pub const BOOLEAN: u32 = 11;
    pub const STRING: u32 = 12;
    /// ms since the Unix epoch in `long_value`.
    pub const DATETIME: u32 = 13;
    pub const DOUBLE_ARRAY: u32 = 31;
    pub const STRING_ARRAY: u32 = 33;
}

/// A `DoubleArray`'s bytes: each value as 8 little-endian bytes.
pub fn double_array(v: &[f64]) -> Value {
    Value::Bytes(v.iter().flat_map(|x| x.to_le_bytes()).collect())
}

/// A `StringArray`'s bytes: each string followed by a NUL.
pub fn string_array<S: AsRef<str>>(v: &[S]) -> Value {
    let mut b = Vec::new();
    for s in v {
        b.extend_from_slice(s.as_ref().as_bytes());
        b.push(0);
    }
    Value::Bytes(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn a_metric_encodes_with_the_schemas_tags() {
        let p = Payload {
            timestamp: Some(1),
            seq: Some(2),
            metrics: vec![Metric {
                name: Some("x".into()),
                alias: Some(3),
                datatype: Some(datatype::DOUBLE),
                value: Some(Value::Double(0.5)),
                ..Default::default()
            }],
        };
        let b = p.encode_to_vec();
        // timestamp (1, varint) = 1; metrics (2, len); seq (3, varint) = 2.
        assert_eq!(&b[..2], &[0x08, 0x01]);
        assert_eq!(b[2], 0x12);
        assert_eq!(&b[b.len() - 2..], &[0x18, 0x02]);
        // Inside the metric: name (1), alias (2), datatype (4), double_value (13, fixed64).
        let m = &b[4..b.len() - 2];
        assert_eq!(&m[..3], &[0x0a, 0x01, b'x']);
        assert_eq!(&m[3..5], &[0x10, 0x03]);
        assert_eq!(&m[5..7], &[0x20, 10]);
        assert_eq!(m[7], (13 << 3) | 1);
        assert_eq!(Payload::decode(&b[..]).unwrap(), p);
    }

    #[test]
    fn arrays_are_little_endian_packed() {
        let Value::Bytes(b) = double_array(&[1.0, -2.5]) else {
            panic!()
        };
        assert_eq!(b.len(), 16);
        assert_eq!(&b[..8], &1.0f64.to_le_bytes());
        let Value::Bytes(s) = string_array(&["auto", "manual"]) else {
            panic!()
        };
        assert_eq!(s, b"auto\0manual\0");
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(Payload::decode(&[0xff, 0xff, 0xff][..]).is_err());
    }
}
