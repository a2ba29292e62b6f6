//! [`Frame`]: the scene as a driving stack has it at one instant, and [`Scene`]: a frame with the
//! future that a recorded scenario adds (for ground truth).
//!
//! A frame is world-frame and holds the current step plus history, nothing of the future:
//! - agents: a type code each, and [`HISTORY`] states (10 past ones and the current one, 10 Hz,
//!   oldest first) of x, y, heading, length, width, vx, vy and valid; z, height and ids are
//!   optional. Any number of agents, no padding;
//! - the ego (the self-driving car): an index into the agents, valid at the current step;
//! - the map as points of polylines (x, y, z, the WOMD road-graph type code, the polyline's id),
//!   the points of one polyline consecutive and in order;
//! - the traffic lights of the current step (x, y, WOMD signal-state code).
//!
//! Every source decodes into this one type — `tf.Example` records ([`super::womd`]), `Scenario`
//! protos ([`super::scenario`]), a stack's own tracks — and the model inputs
//! ([`Frame::inputs`]), the truth grids and the map raster are all computed from it.
//!
//! Positions are f64: a stack's world frame may be UTM (hundreds of kilometres), where an f32
//! is centimetres off. The pipeline subtracts the ego's position in f64 and rounds the
//! difference to f32, which for the f32 positions of WOMD data is exactly the f32 subtraction
//! the reference pipelines do, so records give the inputs they always gave.
//!
//! [`Frame::validate`] names the first bad value (a ragged array, NaN, a type code out of
//! range, an ego that is not valid now); everything that consumes a frame validates it first.
//! The values of invalid states are never read: where the authors' preprocessing reads every
//! history state regardless of its `valid` flag (its box-corner test), it reads what WOMD pads
//! invalid states with, -1 in every field, whatever the frame holds there.

use super::grids::AgentType;
use crate::config::{dims, Preset};
use crate::error::{Error, Result};

/// History states per agent in a frame: 10 past ones and the current one, 10 Hz, oldest first.
pub const HISTORY: usize = dims::STEPS;
/// Index of the current state in a frame's history.
pub const CURRENT: usize = HISTORY - 1;
/// Future states of a recorded scene (8 s at 10 Hz).
pub const FUTURE: usize = 80;

/// A WOMD object type (`Track.ObjectType`, `state/type`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObjectType {
    /// `TYPE_UNSET` (0): never drawn, never an actor class.
    Unset = 0,
    /// `TYPE_VEHICLE` (1).
    Vehicle = 1,
    /// `TYPE_PEDESTRIAN` (2).
    Pedestrian = 2,
    /// `TYPE_CYCLIST` (3).
    Cyclist = 3,
    /// `TYPE_OTHER` (4).
    Other = 4,
}

impl ObjectType {
    /// The type of WOMD code `code` (0..=4), `None` for any other value.
    pub fn from_code(code: i64) -> Option<ObjectType> {
        Some(match code {
            0 => ObjectType::Unset,
            1 => ObjectType::Vehicle,
            2 => ObjectType::Pedestrian,
            3 => ObjectType::Cyclist,
            4 => ObjectType::Other,
            _ => return None,
        })
    }
    /// The WOMD code.
    pub fn code(self) -> i32 {
        self as i32
    }
    /// The occupancy task's class of this type (vehicles, pedestrians, cyclists), if it has one.
    pub fn class(self) -> Option<AgentType> {
        match self {
            ObjectType::Vehicle => Some(AgentType::Vehicle),
            ObjectType::Pedestrian => Some(AgentType::Pedestrian),
            ObjectType::Cyclist => Some(AgentType::Cyclist),
            ObjectType::Unset | ObjectType::Other => None,
        }
    }
}

/// The states of every agent over `steps` time steps, one array per field, agent-major: the
/// state of agent `a` at step `s` is element `a * steps + s` of each.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tracks {
    /// Steps per agent.
    pub steps: usize,
    /// World x of the box centre, metres.
    pub x: Vec<f64>,
    /// World y of the box centre, metres.
    pub y: Vec<f64>,
    /// Box heading in the world frame, radians.
    pub heading: Vec<f32>,
    /// Box length, metres.
    pub length: Vec<f32>,
    /// Box width, metres.
    pub width: Vec<f32>,
    /// Velocity x in the world frame, m/s.
    pub vx: Vec<f32>,
    /// Velocity y in the world frame, m/s.
    pub vy: Vec<f32>,
    /// Whether the state was observed; the other fields of an invalid state are never read.
    pub valid: Vec<bool>,
    /// World z, metres (optional: empty when the source has none).
    pub z: Vec<f64>,
    /// Box height, metres (optional: empty when the source has none).
    pub height: Vec<f32>,
}

impl Tracks {
    /// Tracks of `agents` agents over `steps` steps, every state invalid (WOMD's padding, -1 in
    /// every field), without z or height.
    pub fn invalid(agents: usize, steps: usize) -> Tracks {
        let n = agents * steps;
        Tracks {
            steps,
            x: vec![-1.0; n],
            y: vec![-1.0; n],
            heading: vec![-1.0; n],
            length: vec![-1.0; n],
            width: vec![-1.0; n],
            vx: vec![-1.0; n],
            vy: vec![-1.0; n],
            valid: vec![false; n],
            z: Vec::new(),
            height: Vec::new(),
        }
    }
    /// Number of agents (`valid.len() / steps`).
    pub fn agents(&self) -> usize {
        self.valid.len().checked_div(self.steps).unwrap_or(0)
    }
    /// Index of agent `a`'s state at step `s`.
    pub fn at(&self, a: usize, s: usize) -> usize {
        a * self.steps + s
    }

    /// Check that every field has `agents * steps` values (z and height: that or none) and that
    /// the valid states are finite with non-negative sizes. `what` names the tracks in errors.
    fn check(&self, what: &str, agents: usize) -> Result<()> {
        let n = agents * self.steps;
        let lens: [(&str, usize); 8] = [
            ("x", self.x.len()),
            ("y", self.y.len()),
            ("heading", self.heading.len()),
            ("length", self.length.len()),
            ("width", self.width.len()),
            ("vx", self.vx.len()),
            ("vy", self.vy.len()),
            ("valid", self.valid.len()),
        ];
        for (field, len) in lens {
            if len != n {
                return Err(Error::frame(
                    format!("{what}/{field}"),
                    format!("has {len} values, expected {n} ({agents} agents x {} steps)", self.steps),
                ));
            }
        }
        for (field, len) in [("z", self.z.len()), ("height", self.height.len())] {
            if len != 0 && len != n {
                return Err(Error::frame(format!("{what}/{field}"), format!("has {len} values, expected {n} or none")));
            }
        }
        for i in (0..n).filter(|&i| self.valid[i]) {
            let (a, s) = (i / self.steps, i % self.steps);
            let at = || format!("agent {a} step {s}");
            let values: [(&str, f64); 7] = [
                ("x", self.x[i]),
                ("y", self.y[i]),
                ("heading", self.heading[i] as f64),
                ("length", self.length[i] as f64),
                ("width", self.width[i] as f64),
                ("vx", self.vx[i] as f64),
                ("vy", self.vy[i] as f64),
            ];
            for (field, v) in values {
                if !v.is_finite() {
                    return Err(Error::frame(format!("{what}/{field}"), format!("{} is {v} in a valid state", at())));
                }
            }
            for (field, v) in [("length", self.length[i]), ("width", self.width[i])] {
                if v < 0.0 {
                    return Err(Error::frame(format!("{what}/{field}"), format!("{} is negative ({v})", at())));
                }
            }
        }
        Ok(())
    }
}

/// The agents of a frame: a type each and their history.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Agents {
    /// Object type per agent.
    pub kind: Vec<ObjectType>,
    /// Track id per agent (optional: empty when the source has none).
    pub id: Vec<i64>,
    /// [`HISTORY`] states per agent, oldest first.
    pub history: Tracks,
}

impl Agents {
    /// Number of agents.
    pub fn len(&self) -> usize {
        self.kind.len()
    }
    /// Whether there is no agent.
    pub fn is_empty(&self) -> bool {
        self.kind.is_empty()
    }
}

/// The map as road-graph points: polylines one after another, each point with its polyline's
/// WOMD road-graph type and id.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MapPoints {
    /// World x, metres.
    pub x: Vec<f64>,
    /// World y, metres.
    pub y: Vec<f64>,
    /// World z, metres.
    pub z: Vec<f64>,
    /// WOMD road-graph type code (1..3 lane centres, 6..13 road lines, 15/16 road edges, 17 stop
    /// signs, 18 crosswalks, 19 speed bumps, 20 driveways; 0..=20 accepted).
    pub kind: Vec<i32>,
    /// The polyline a point belongs to.
    pub id: Vec<i64>,
}

/// The largest WOMD road-graph type code (20, driveways).
pub const MAX_ROAD_TYPE: i32 = 20;

impl MapPoints {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.kind.len()
    }
    /// Whether there is no point.
    pub fn is_empty(&self) -> bool {
        self.kind.is_empty()
    }
    /// Append one polyline (a polygon's first point repeated at its end is not needed: the
    /// raster closes crosswalks and speed bumps itself).
    pub fn push_polyline(&mut self, id: i64, kind: i32, points: &[[f64; 3]]) {
        for p in points {
            self.x.push(p[0]);
            self.y.push(p[1]);
            self.z.push(p[2]);
            self.kind.push(kind);
            self.id.push(id);
        }
    }
    fn check(&self) -> Result<()> {
        let n = self.kind.len();
        for (field, len) in [("x", self.x.len()), ("y", self.y.len()), ("z", self.z.len()), ("id", self.id.len())] {
            if len != n {
                return Err(Error::frame(format!("map/{field}"), format!("has {len} values, `map/type` has {n}")));
            }
        }
        for i in 0..n {
            for (field, v) in [("x", self.x[i]), ("y", self.y[i]), ("z", self.z[i])] {
                if !v.is_finite() {
                    return Err(Error::frame(format!("map/{field}"), format!("point {i} is {v}")));
                }
            }
            if !(0..=MAX_ROAD_TYPE).contains(&self.kind[i]) {
                return Err(Error::frame(
                    "map/type",
                    format!("point {i} has type {}, not a WOMD road-graph type (0..={MAX_ROAD_TYPE})", self.kind[i]),
                ));
            }
        }
        Ok(())
    }
}

/// The traffic lights of the current step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Lights {
    /// World x of the stop point, metres.
    pub x: Vec<f64>,
    /// World y of the stop point, metres.
    pub y: Vec<f64>,
    /// WOMD `TrafficSignalLaneState.State` code (0 unknown, 1..3 arrow stop/caution/go, 4..6
    /// stop/caution/go, 7/8 flashing stop/caution).
    pub state: Vec<i32>,
}

/// The largest WOMD signal-state code (8, flashing caution).
pub const MAX_LIGHT_STATE: i32 = 8;

impl Lights {
    /// Number of lights.
    pub fn len(&self) -> usize {
        self.state.len()
    }
    /// Whether there is no light.
    pub fn is_empty(&self) -> bool {
        self.state.is_empty()
    }
    fn check(&self) -> Result<()> {
        let n = self.state.len();
        for (field, len) in [("x", self.x.len()), ("y", self.y.len())] {
            if len != n {
                return Err(Error::frame(format!("lights/{field}"), format!("has {len} values, `lights/state` has {n}")));
            }
        }
        for i in 0..n {
            for (field, v) in [("x", self.x[i]), ("y", self.y[i])] {
                if !v.is_finite() {
                    return Err(Error::frame(format!("lights/{field}"), format!("light {i} is {v}")));
                }
            }
            if !(0..=MAX_LIGHT_STATE).contains(&self.state[i]) {
                return Err(Error::frame(
                    "lights/state",
                    format!("light {i} has state {}, not a WOMD signal state (0..={MAX_LIGHT_STATE})", self.state[i]),
                ));
            }
        }
        Ok(())
    }
}

/// One instant of a scene, world frame: the agents' history, the ego, the map and the lights.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    /// A name for messages and scene files (a record's `scenario/id`; may be empty).
    pub scenario_id: String,
    /// The agents and their history.
    pub agents: Agents,
    /// The ego (self-driving car): an index into the agents.
    pub ego: usize,
    /// The road graph.
    pub map: MapPoints,
    /// The traffic lights of the current step.
    pub lights: Lights,
}

impl Frame {
    /// Check the frame: consistent lengths, [`HISTORY`] steps, finite values in valid states,
    /// type and state codes in range, an ego that is valid now. The first problem is a
    /// [`Error::Frame`] naming the field (`agents/x`, `ego`, `map/type`, ...).
    pub fn validate(&self) -> Result<()> {
        let n = self.agents.len();
        let h = &self.agents.history;
        if h.steps != HISTORY {
            return Err(Error::frame("agents", format!("has {} history steps, expected {HISTORY}", h.steps)));
        }
        h.check("agents", n)?;
        if !self.agents.id.is_empty() && self.agents.id.len() != n {
            return Err(Error::frame("agents/id", format!("has {} values, `agents/type` has {n}", self.agents.id.len())));
        }
        if self.ego >= n {
            return Err(Error::frame("ego", format!("is {}, but the frame has {n} agents", self.ego)));
        }
        if !h.valid[h.at(self.ego, CURRENT)] {
            return Err(Error::frame("ego", format!("agent {} is not valid at the current step", self.ego)));
        }
        self.map.check()?;
        self.lights.check()
    }

    /// The model inputs for `preset`, batch of one (validates the frame first).
    pub fn inputs(&self, preset: Preset) -> Result<crate::io::Inputs> {
        Ok(super::FrameInputs::new(self, preset)?.inputs)
    }
}

/// A recorded scene: a frame and the same agents' future (for the ground truth).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    /// The current step and history.
    pub frame: Frame,
    /// [`FUTURE`] states per agent of `frame.agents`, in the same order.
    pub future: Tracks,
}

impl Scene {
    /// Steps of the recording at which a frame with a full history exists: the recorded
    /// current step (10) and every later one, `10..=90` for a 91-step record.
    pub fn replay_steps(&self) -> std::ops::RangeInclusive<usize> {
        CURRENT..=CURRENT + self.future.steps
    }

    /// The frame a stack would have had at recording step `step` (see [`Scene::replay_steps`]):
    /// the agents' states `step - 10 ..= step` only, nothing later. The map and the traffic
    /// lights are the recorded current step's (a `tf.Example` keeps no later lights). The ego
    /// may be invalid at `step`: the frame then fails [`Frame::validate`]. `None` for a step
    /// outside the recording.
    pub fn frame_at(&self, step: usize) -> Option<Frame> {
        if !self.replay_steps().contains(&step) {
            return None;
        }
        let (h, fut) = (&self.frame.agents.history, &self.future);
        let n = self.frame.agents.len();
        let mut t = Tracks { steps: HISTORY, ..Tracks::default() };
        let state = |a: usize, s: usize| if s < HISTORY { (h, h.at(a, s)) } else { (fut, fut.at(a, s - HISTORY)) };
        let with_z = !h.z.is_empty() && !fut.z.is_empty();
        let with_height = !h.height.is_empty() && !fut.height.is_empty();
        for a in 0..n {
            for s in step - CURRENT..=step {
                let (src, i) = state(a, s);
                t.x.push(src.x[i]);
                t.y.push(src.y[i]);
                t.heading.push(src.heading[i]);
                t.length.push(src.length[i]);
                t.width.push(src.width[i]);
                t.vx.push(src.vx[i]);
                t.vy.push(src.vy[i]);
                t.valid.push(src.valid[i]);
                if with_z {
                    t.z.push(src.z[i]);
                }
                if with_height {
                    t.height.push(src.height[i]);
                }
            }
        }
        let agents = Agents { kind: self.frame.agents.kind.clone(), id: self.frame.agents.id.clone(), history: t };
        let f = &self.frame;
        Some(Frame { scenario_id: f.scenario_id.clone(), agents, ego: f.ego, map: f.map.clone(), lights: f.lights.clone() })
    }

    /// Check the frame and the future (same agents, [`FUTURE`] steps, finite valid states).
    pub fn validate(&self) -> Result<()> {
        self.frame.validate()?;
        if self.future.steps != FUTURE {
            return Err(Error::frame("future", format!("has {} steps, expected {FUTURE}", self.future.steps)));
        }
        self.future.check("future", self.frame.agents.len())
    }
}
