//! WOMD `Scenario` protos (`scenario.proto`) into [`Scene`]s, by the rules of Waymo's own
//! converter (`scenario_conversion.cc`).

use super::frame::Scene;
use crate::error::{Error, Result};

/// Decode a serialized `Scenario` into a scene; `index` names the record in errors.
pub fn decode(_payload: &[u8], index: usize) -> Result<Scene> {
    Err(Error::record("", index as u64, "WOMD `Scenario` records are not read yet"))
}
