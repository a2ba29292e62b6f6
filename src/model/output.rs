//! MODEL.md section 12: logits `[B,256,256,32]`, channel `4k + c`.

use super::builder::Builder;
use super::graph::{Op, TensorId};
use crate::config::dims;

/// The logits `[B,256,256,32]` from the decoder's occupancy and flow heads `[B,8,256,256,2]`
/// (section 12; channel `4k + c` for waypoint `k`).
pub fn logits(b: &mut Builder, occ: TensorId, flow: TensorId) -> TensorId {
    b.section("12");
    let s = b.shape(occ).to_vec();
    b.node("output.logits", Op::Logits, &[occ, flow], vec![s[0], s[2], s[3], dims::LOGITS])
}
