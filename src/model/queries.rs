//! MODEL.md section 8: the per-waypoint queries `[B,8,16,16,384]`.

use super::builder::Builder;
use super::graph::{Op, TensorId};
use crate::config::{dims, Preset};

/// The per-waypoint queries `[B,8,16,16,384]` from S3 (section 8): `paper` adds the FG-MSA flow
/// embedding to Qf per waypoint, `challenge` repeats S3 eight times.
pub fn queries(b: &mut Builder, s3: TensorId) -> TensorId {
    let q = match b.g.preset {
        Preset::Paper => {
            let (qf, flow_embed) = super::fgmsa::fgmsa(b, s3);
            b.section("8");
            b.add("cross.query", flow_embed, qf, Some(1))
        }
        Preset::Challenge => {
            b.section("8");
            let mut s = b.shape(s3).to_vec();
            s.insert(1, dims::WAYPOINTS);
            b.node("cross.query", Op::Repeat { n: dims::WAYPOINTS }, &[s3], s)
        }
    };
    b.mark(q, "inter.cross.query");
    q
}
