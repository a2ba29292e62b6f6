//! Metrics over many scenes, as sums and counts that merge exactly.
//!
//! Over a data set, each scene contributes its seven values as the official function returns
//! them (0 where no waypoint counts), and the result is their mean over scenes; per waypoint,
//! the mean over the scenes where that waypoint counted. The sums are kept in exact fixed point
//! (integers in units of 2^-64, serialised as decimal strings), so adding scenes in any order and
//! merging the parts of a sharded run in any grouping give bit-identical results: `eval --merge`
//! prints exactly what one process would.

use super::{Inclusion, Metric, SceneMetrics, NUM_METRICS};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Fixed-point scale: one unit is 2^-64. Every f32 of magnitude >= 2^-41 is exact in it.
const SCALE: f64 = 18446744073709551616.0; // 2^64

/// An exact, order-independent sum of f32 values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExactSum(i128);

impl ExactSum {
    /// Add `v` exactly (rounded to 2^-64); fails if `v` is not finite, out of range or the sum
    /// overflows.
    pub fn add(&mut self, v: f32) -> Result<()> {
        let units = f64::from(v) * SCALE;
        if !units.is_finite() || units.abs() >= 2f64.powi(100) {
            return Err(Error::other("metrics aggregate", format!("value {v} is out of range for exact summation")));
        }
        self.0 = self.0.checked_add(units.round() as i128).ok_or_else(|| Error::other("metrics aggregate", "sum overflow"))?;
        Ok(())
    }
    /// Add another sum; fails on overflow.
    pub fn merge(&mut self, o: ExactSum) -> Result<()> {
        self.0 = self.0.checked_add(o.0).ok_or_else(|| Error::other("metrics aggregate", "sum overflow"))?;
        Ok(())
    }
    /// The sum as f64 (rounded once, here).
    pub fn value(self) -> f64 {
        self.0 as f64 / SCALE
    }
}

impl Serialize for ExactSum {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.0.to_string())
    }
}

impl<'de> Deserialize<'de> for ExactSum {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse::<i128>().map(ExactSum).map_err(|e| serde::de::Error::custom(format!("exact sum `{s}`: {e}")))
    }
}

/// The sums of one metric.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MetricSums {
    /// Sum over scenes of the scene value (0 for scenes where no waypoint counted).
    pub scene_sum: ExactSum,
    /// Per waypoint: sum over the scenes where it counted.
    pub waypoint_sum: Vec<ExactSum>,
    /// Per waypoint: how many scenes it counted in.
    pub waypoint_count: Vec<u64>,
}

/// Mergeable metric state of any number of scenes (the JSON of `eval --shard`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    /// Number of scenes added.
    pub scenes: u64,
    /// Waypoints per scene (8); every added scene must have this many.
    pub waypoints: usize,
    /// Keyed by Waymo's names (`vehicles_observed_auc`, ...); all seven are present.
    pub metrics: BTreeMap<String, MetricSums>,
    /// Totals of `num_waypoints_with_{observed_occupancy, occluded_occupancy, flow}`.
    pub counts: BTreeMap<String, u64>,
}

impl Aggregate {
    /// An empty aggregate for scenes of `waypoints` waypoints.
    pub fn new(waypoints: usize) -> Self {
        let sums = MetricSums {
            scene_sum: ExactSum::default(),
            waypoint_sum: vec![ExactSum::default(); waypoints],
            waypoint_count: vec![0; waypoints],
        };
        Aggregate {
            scenes: 0,
            waypoints,
            metrics: Metric::ALL.iter().map(|m| (m.name().to_string(), sums.clone())).collect(),
            counts: Inclusion::ALL.iter().map(|i| (i.count_name().to_string(), 0)).collect(),
        }
    }

    /// Check the structure (after reading a part from JSON).
    pub fn validate(&self, origin: &str) -> Result<()> {
        let bad = |d: String| Err(Error::format(origin, d));
        for m in Metric::ALL {
            let Some(s) = self.metrics.get(m.name()) else { return bad(format!("metric `{}` is missing", m.name())) };
            if s.waypoint_sum.len() != self.waypoints || s.waypoint_count.len() != self.waypoints {
                return bad(format!("metric `{}` does not have {} waypoints", m.name(), self.waypoints));
            }
            if let Some(k) = s.waypoint_count.iter().position(|&c| c > self.scenes) {
                return bad(format!("metric `{}` waypoint {k} counts more scenes than the part has", m.name()));
            }
        }
        if self.metrics.len() != NUM_METRICS {
            return bad(format!("{} metrics, expected {NUM_METRICS}", self.metrics.len()));
        }
        for i in Inclusion::ALL {
            if !self.counts.contains_key(i.count_name()) {
                return bad(format!("count `{}` is missing", i.count_name()));
            }
        }
        Ok(())
    }

    fn sums_mut(&mut self, m: Metric) -> &mut MetricSums {
        self.metrics.get_mut(m.name()).expect("all metrics present")
    }

    /// The sums of metric `m`.
    pub fn sums(&self, m: Metric) -> &MetricSums {
        &self.metrics[m.name()]
    }

    /// Add one scene.
    pub fn add(&mut self, scene: &SceneMetrics) -> Result<()> {
        if scene.waypoints() != self.waypoints {
            return Err(Error::other(
                "metrics aggregate",
                format!("scene has {} waypoints, the aggregate {}", scene.waypoints(), self.waypoints),
            ));
        }
        for m in Metric::ALL {
            let s = self.sums_mut(m);
            s.scene_sum.add(scene.get(m))?;
            for (k, v) in scene.per_waypoint.iter().enumerate() {
                if let Some(v) = v[m.index()] {
                    s.waypoint_sum[k].add(v)?;
                    s.waypoint_count[k] += 1;
                }
            }
        }
        for (i, inc) in Inclusion::ALL.iter().enumerate() {
            *self.counts.get_mut(inc.count_name()).expect("all counts present") += u64::from(scene.counts[i]);
        }
        self.scenes += 1;
        Ok(())
    }

    /// Add another aggregate (a shard's part) to this one.
    pub fn merge(&mut self, other: &Aggregate) -> Result<()> {
        if other.waypoints != self.waypoints {
            return Err(Error::other(
                "metrics merge",
                format!("parts with {} and {} waypoints cannot be merged", self.waypoints, other.waypoints),
            ));
        }
        for m in Metric::ALL {
            let o = other.sums(m).clone();
            let s = self.sums_mut(m);
            s.scene_sum.merge(o.scene_sum)?;
            for k in 0..s.waypoint_sum.len() {
                s.waypoint_sum[k].merge(o.waypoint_sum[k])?;
                s.waypoint_count[k] += o.waypoint_count[k];
            }
        }
        for (k, v) in &other.counts {
            *self.counts.entry(k.clone()).or_default() += v;
        }
        self.scenes += other.scenes;
        Ok(())
    }

    /// The means.
    pub fn summary(&self) -> Summary {
        let mut overall = [0f64; NUM_METRICS];
        let mut per_waypoint = vec![[None; NUM_METRICS]; self.waypoints];
        for m in Metric::ALL {
            let s = self.sums(m);
            if self.scenes > 0 {
                overall[m.index()] = s.scene_sum.value() / self.scenes as f64;
            }
            for (k, row) in per_waypoint.iter_mut().enumerate() {
                if s.waypoint_count[k] > 0 {
                    row[m.index()] = Some(s.waypoint_sum[k].value() / s.waypoint_count[k] as f64);
                }
            }
        }
        let counts = Inclusion::ALL.map(|i| self.counts.get(i.count_name()).copied().unwrap_or(0));
        Summary { scenes: self.scenes, overall, per_waypoint, counts }
    }
}

/// Means over scenes (overall and per waypoint) and the waypoint counts.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Number of scenes.
    pub scenes: u64,
    /// Mean over scenes of each scene value, indexed by [`Metric::index`].
    pub overall: [f64; NUM_METRICS],
    /// Mean over the scenes where waypoint k counted; `None` where none did.
    pub per_waypoint: Vec<[Option<f64>; NUM_METRICS]>,
    /// Totals of the three `num_waypoints_with_*` counts.
    pub counts: [u64; 3],
}

impl Summary {
    /// The overall mean of metric `m`.
    pub fn get(&self, m: Metric) -> f64 {
        self.overall[m.index()]
    }

    /// One JSON object keyed by Waymo's names, with the counts and `per_waypoint` lists
    /// (null where no scene counted), in the layout of the golden `metrics.json`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut o = serde_json::Map::new();
        for m in Metric::ALL {
            o.insert(m.name().into(), self.get(m).into());
        }
        for (i, inc) in Inclusion::ALL.iter().enumerate() {
            o.insert(inc.count_name().into(), self.counts[i].into());
        }
        o.insert("scenes".into(), self.scenes.into());
        let mut pw = serde_json::Map::new();
        for m in Metric::ALL {
            let list: Vec<serde_json::Value> =
                self.per_waypoint.iter().map(|v| v[m.index()].map_or(serde_json::Value::Null, Into::into)).collect();
            pw.insert(m.short_name().into(), list.into());
        }
        o.insert("per_waypoint".into(), pw.into());
        serde_json::Value::Object(o)
    }

    /// A human-readable table: overall values, then one column per waypoint (t = 1..8 s).
    pub fn to_table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{} scene(s)", self.scenes);
        let _ = write!(s, "{:<36} {:>9}", "metric", "overall");
        for k in 0..self.per_waypoint.len() {
            let _ = write!(s, " {:>8}", format!("t={}s", k + 1));
        }
        s.push('\n');
        for m in Metric::ALL {
            let _ = write!(s, "{:<36} {:>9.6}", m.name(), self.get(m));
            for v in &self.per_waypoint {
                match v[m.index()] {
                    Some(x) => {
                        let _ = write!(s, " {x:>8.4}");
                    }
                    None => {
                        let _ = write!(s, " {:>8}", "-");
                    }
                }
            }
            s.push('\n');
        }
        for (i, inc) in Inclusion::ALL.iter().enumerate() {
            let _ = writeln!(s, "{:<36} {:>9}", inc.count_name(), self.counts[i]);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(seed: u32) -> SceneMetrics {
        // Deterministic but irregular values; waypoint 3 counts only for odd seeds.
        let mut per_waypoint = Vec::new();
        for k in 0..8u32 {
            let mut v = [None; NUM_METRICS];
            for m in 0..NUM_METRICS as u32 {
                if k != 3 || seed % 2 == 1 {
                    v[m as usize] = Some(((seed * 7919 + k * 104729 + m * 1299709) % 100003) as f32 / 100003.0 * 3.7);
                }
            }
            per_waypoint.push(v);
        }
        let mut values = [0f32; NUM_METRICS];
        for m in 0..NUM_METRICS {
            let vals: Vec<f32> = per_waypoint.iter().filter_map(|v| v[m]).collect();
            values[m] = vals.iter().sum::<f32>() / vals.len() as f32;
        }
        SceneMetrics { values, per_waypoint, counts: [8, 8, 8 - seed.is_multiple_of(2) as u32] }
    }

    #[test]
    fn shards_merge_to_the_single_process_result() {
        let scenes: Vec<SceneMetrics> = (0..23).map(scene).collect();
        let mut whole = Aggregate::new(8);
        for s in &scenes {
            whole.add(s).unwrap();
        }
        for n in [2, 3, 5] {
            let mut merged = Aggregate::new(8);
            for k in (0..n).rev() {
                let mut part = Aggregate::new(8);
                for s in scenes.iter().skip(k).step_by(n) {
                    part.add(s).unwrap();
                }
                let json = serde_json::to_string(&part).unwrap();
                let back: Aggregate = serde_json::from_str(&json).unwrap();
                back.validate("part").unwrap();
                merged.merge(&back).unwrap();
            }
            assert_eq!(merged, whole);
            assert_eq!(merged.summary(), whole.summary());
        }
        let s = whole.summary();
        assert_eq!(s.scenes, 23);
        // Waypoint 3 counted in the 11 odd scenes only.
        assert_eq!(whole.sums(Metric::FlowEpe).waypoint_count[3], 11);
        let direct: f64 = scenes.iter().map(|s| f64::from(s.values[0])).sum::<f64>() / 23.0;
        assert!((s.overall[0] - direct).abs() < 1e-12);
    }
}
