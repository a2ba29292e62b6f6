//! The protobuf messages of a TensorBundle index, derived with prost (no protoc).
//!
//! Field numbers follow TensorFlow's `tensorflow/core/protobuf/tensor_bundle.proto`,
//! `framework/tensor_shape.proto`, `framework/versions.proto` and `framework/types.proto`.

/// `BundleHeaderProto`, stored under the empty key.
#[derive(Clone, PartialEq, prost::Message)]
pub struct BundleHeaderProto {
    /// `num_shards` (1): the number of data files `PREFIX.data-*-of-NNNNN`.
    #[prost(int32, tag = "1")]
    pub num_shards: i32,
    /// `endianness` (2): 0 = little-endian, 1 = big-endian (affects the tensor bytes only).
    #[prost(int32, tag = "2")]
    pub endianness: i32,
    /// `version` (3): the bundle format version of the writer.
    #[prost(message, optional, tag = "3")]
    pub version: Option<VersionDef>,
}

/// `VersionDef`: a format version and which readers may consume it (not checked on import).
#[derive(Clone, PartialEq, prost::Message)]
pub struct VersionDef {
    /// `producer` (1): the version of the writer.
    #[prost(int32, tag = "1")]
    pub producer: i32,
    /// `min_consumer` (2): the oldest reader version that can read it.
    #[prost(int32, tag = "2")]
    pub min_consumer: i32,
    /// `bad_consumers` (3): reader versions that must not read it.
    #[prost(int32, repeated, tag = "3")]
    pub bad_consumers: Vec<i32>,
}

/// `BundleEntryProto`: where one tensor's bytes lie and what they are.
#[derive(Clone, PartialEq, prost::Message)]
pub struct BundleEntryProto {
    /// `dtype` (1): a `DataType` enum value (see [`DataType`]).
    #[prost(int32, tag = "1")]
    pub dtype: i32,
    /// `shape` (2): the tensor's dimensions.
    #[prost(message, optional, tag = "2")]
    pub shape: Option<TensorShapeProto>,
    /// `shard_id` (3): the data shard holding the bytes, 0-based.
    #[prost(int32, tag = "3")]
    pub shard_id: i32,
    /// `offset` (4): byte offset of the tensor within that shard.
    #[prost(int64, tag = "4")]
    pub offset: i64,
    /// `size` (5): byte length of the tensor.
    #[prost(int64, tag = "5")]
    pub size: i64,
    /// `crc32c` (6): masked CRC32C of the tensor bytes ([`super::table::mask_crc`]).
    #[prost(fixed32, tag = "6")]
    pub crc32c: u32,
    /// `slices` (7): non-empty for a partitioned variable (its slices are stored under other
    /// keys).
    #[prost(message, repeated, tag = "7")]
    pub slices: Vec<TensorSliceProto>,
}

/// `TensorShapeProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct TensorShapeProto {
    /// `dim` (2): the dimensions, outermost first (none for a scalar).
    #[prost(message, repeated, tag = "2")]
    pub dim: Vec<Dim>,
    /// `unknown_rank` (3): the rank is unknown (refused on import).
    #[prost(bool, tag = "3")]
    pub unknown_rank: bool,
}

/// `TensorShapeProto.Dim`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Dim {
    /// `size` (1): the dimension's size (-1 means unknown; a negative size is refused).
    #[prost(int64, tag = "1")]
    pub size: i64,
    /// `name` (2): an optional dimension name (unused).
    #[prost(string, tag = "2")]
    pub name: String,
}

/// `TensorSliceProto`: only its presence matters here (partitioned variables are refused).
#[derive(Clone, PartialEq, prost::Message)]
pub struct TensorSliceProto {}

/// The `DataType` values a checkpoint of this model can hold (`framework/types.proto`).
///
/// ```
/// use strajnet::weights::tf_import::proto::DataType;
/// assert_eq!(DataType::from_proto(1), DataType::Float);
/// assert_eq!(DataType::Half.to_proto(), 19);
/// assert_eq!(DataType::from_proto(23), DataType::Other(23));
/// assert_eq!((DataType::Double.name(), DataType::Double.size()), ("DT_DOUBLE".to_string(), Some(8)));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DataType {
    /// `DT_FLOAT` (1): f32, the dtype of trained weights.
    Float,
    /// `DT_DOUBLE` (2): f64 (the stored Swin shift masks).
    Double,
    /// `DT_INT32` (3).
    Int32,
    /// `DT_UINT8` (4).
    Uint8,
    /// `DT_INT8` (6).
    Int8,
    /// `DT_STRING` (7): variable-size elements (the object graph).
    String,
    /// `DT_INT64` (9).
    Int64,
    /// `DT_BOOL` (10).
    Bool,
    /// `DT_BFLOAT16` (14).
    Bfloat16,
    /// `DT_HALF` (19): f16.
    Half,
    /// Any other enum value, kept as is.
    Other(i32),
}

impl DataType {
    /// The variant of a `DataType` enum value; unknown values become [`DataType::Other`].
    pub fn from_proto(v: i32) -> DataType {
        match v {
            1 => DataType::Float,
            2 => DataType::Double,
            3 => DataType::Int32,
            4 => DataType::Uint8,
            6 => DataType::Int8,
            7 => DataType::String,
            9 => DataType::Int64,
            10 => DataType::Bool,
            14 => DataType::Bfloat16,
            19 => DataType::Half,
            other => DataType::Other(other),
        }
    }
    /// The `DataType` enum value (the inverse of [`from_proto`](Self::from_proto)).
    pub fn to_proto(self) -> i32 {
        match self {
            DataType::Float => 1,
            DataType::Double => 2,
            DataType::Int32 => 3,
            DataType::Uint8 => 4,
            DataType::Int8 => 6,
            DataType::String => 7,
            DataType::Int64 => 9,
            DataType::Bool => 10,
            DataType::Bfloat16 => 14,
            DataType::Half => 19,
            DataType::Other(v) => v,
        }
    }
    /// Bytes per element, for fixed-size types.
    pub fn size(self) -> Option<usize> {
        match self {
            DataType::Float | DataType::Int32 => Some(4),
            DataType::Double | DataType::Int64 => Some(8),
            DataType::Uint8 | DataType::Int8 | DataType::Bool => Some(1),
            DataType::Bfloat16 | DataType::Half => Some(2),
            DataType::String | DataType::Other(_) => None,
        }
    }
    /// The TensorFlow name (`DT_FLOAT`, ...), for messages.
    pub fn name(self) -> String {
        match self {
            DataType::Float => "DT_FLOAT".into(),
            DataType::Double => "DT_DOUBLE".into(),
            DataType::Int32 => "DT_INT32".into(),
            DataType::Uint8 => "DT_UINT8".into(),
            DataType::Int8 => "DT_INT8".into(),
            DataType::String => "DT_STRING".into(),
            DataType::Int64 => "DT_INT64".into(),
            DataType::Bool => "DT_BOOL".into(),
            DataType::Bfloat16 => "DT_BFLOAT16".into(),
            DataType::Half => "DT_HALF".into(),
            DataType::Other(v) => format!("DataType {v}"),
        }
    }
}
