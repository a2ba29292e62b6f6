//! The `tf.Example` protocol buffers (tensorflow/core/example/{example,feature}.proto), derived
//! with prost so that no `protoc` is needed. Field numbers follow the .proto files.

use std::collections::HashMap;

/// `tensorflow.Example`: one record of a WOMD TFRecord file.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Example {
    /// The named features (absent in an empty message).
    #[prost(message, optional, tag = "1")]
    pub features: Option<Features>,
}

/// `tensorflow.Features`: the feature map of an example.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Features {
    /// Feature name (`state/past/x`, ...) to value.
    #[prost(map = "string, message", tag = "1")]
    pub feature: HashMap<String, Feature>,
}

/// `tensorflow.Feature`: one named value list.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Feature {
    /// The list, whichever of the three types it has (`None` if unset).
    #[prost(oneof = "Kind", tags = "1, 2, 3")]
    pub kind: Option<Kind>,
}

/// The `oneof kind` of a `Feature`.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum Kind {
    /// `bytes_list` (field 1).
    #[prost(message, tag = "1")]
    BytesList(BytesList),
    /// `float_list` (field 2).
    #[prost(message, tag = "2")]
    FloatList(FloatList),
    /// `int64_list` (field 3).
    #[prost(message, tag = "3")]
    Int64List(Int64List),
}

/// `tensorflow.BytesList`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct BytesList {
    /// The byte strings.
    #[prost(bytes = "vec", repeated, tag = "1")]
    pub value: Vec<Vec<u8>>,
}

/// `tensorflow.FloatList`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct FloatList {
    /// The list's values.
    #[prost(float, repeated, tag = "1")]
    pub value: Vec<f32>,
}

/// `tensorflow.Int64List`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Int64List {
    /// The list's values.
    #[prost(int64, repeated, tag = "1")]
    pub value: Vec<i64>,
}

impl Kind {
    /// The proto field's name, for error messages.
    pub fn name(&self) -> &'static str {
        match self {
            Kind::BytesList(_) => "bytes_list",
            Kind::FloatList(_) => "float_list",
            Kind::Int64List(_) => "int64_list",
        }
    }
}

impl Example {
    /// Build an example from named features (used by tests to make records).
    pub fn from_features(features: impl IntoIterator<Item = (String, Kind)>) -> Example {
        let feature = features.into_iter().map(|(k, v)| (k, Feature { kind: Some(v) })).collect();
        Example { features: Some(Features { feature }) }
    }
}
