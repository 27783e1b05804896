//! The scoring observation: 51 frames (t = 0 … 5 s at 0.1 s) of object boxes (spec §3.3).
//!
//! 10 Hz input is used as given. 2 Hz ground truth (11 keyframes) is interpolated as NAVSIM's metric caching does:
//! per track, linear `interp1d` of (x, y, unwrapped heading, vx, vy) over its own keyframe times
//! `k·0.5`, queried at `i·0.1` (so `15·0.1 = 1.5000000000000002` lies *after* a track ending at 1.5 s), with no
//! extrapolation; a track seen in exactly one keyframe keeps its original box in all 51 frames.
//! Every track's *first appearance* (`unique_objects`) supplies the type and velocity used for "stopped".

use std::collections::HashMap;

use crate::angle::{normalize_angle, unwrap};
use crate::geometry::{Aabb, Point, Quad};
use crate::scenario::{AgentBox, AgentFrames, AgentKind};
use crate::NUM_OBSERVATION_FRAMES;

/// A track and its first appearance.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub token: String,
    pub kind: AgentKind,
    /// Velocity at the first appearance (world frame), m/s.
    pub first_velocity: [f64; 2],
    /// Heading at the first appearance, rad.
    pub first_heading: f64,
}

impl Track {
    /// nuPlan `is_track_stopped`: static objects always; agents when |v| ≤ 0.05 m/s at their first appearance.
    pub fn is_stopped(&self) -> bool {
        if !self.kind.is_agent() {
            return true;
        }
        self.first_velocity[0].hypot(self.first_velocity[1]) <= 0.05
    }
}

/// One object box in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ObservedBox {
    /// Index into [`Observation::tracks`].
    pub track: usize,
    pub center: Point,
    pub heading: f64,
    pub velocity: [f64; 2],
    pub quad: Quad,
    pub aabb: Aabb,
    /// GEOS centroid of the box polygon.
    pub centroid: Point,
}

/// The 51-frame observation.
#[derive(Clone, Debug, Default)]
pub struct Observation {
    pub tracks: Vec<Track>,
    pub frames: Vec<Vec<ObservedBox>>,
}

fn observed(track: usize, x: f64, y: f64, heading: f64, length: f64, width: f64, velocity: [f64; 2]) -> ObservedBox {
    let center = Point::new(x, y);
    let quad = Quad::from_center(&center, heading, length, width);
    ObservedBox { track, center, heading, velocity, aabb: quad.aabb(), centroid: quad.centroid(), quad }
}

fn velocity_of(b: &AgentBox) -> [f64; 2] {
    if b.kind.is_agent() {
        [b.vx, b.vy]
    } else {
        [0.0, 0.0]
    }
}

impl Observation {
    /// Builds the scoring observation from validated agent frames.
    pub fn build(agents: &AgentFrames) -> Observation {
        if agents.frames.len() == NUM_OBSERVATION_FRAMES {
            Self::direct(&agents.frames)
        } else {
            Self::interpolated(&agents.frames, agents.dt_s)
        }
    }

    fn direct(frames: &[Vec<AgentBox>]) -> Observation {
        let mut index: HashMap<&str, usize> = HashMap::new();
        let mut tracks = Vec::new();
        let mut out = Vec::with_capacity(frames.len());
        for frame in frames {
            let mut boxes = Vec::with_capacity(frame.len());
            for b in frame {
                let ti = *index.entry(b.id.as_str()).or_insert_with(|| {
                    tracks.push(Track {
                        token: b.id.clone(),
                        kind: b.kind,
                        first_velocity: velocity_of(b),
                        first_heading: b.heading,
                    });
                    tracks.len() - 1
                });
                boxes.push(observed(ti, b.x, b.y, b.heading, b.length, b.width, velocity_of(b)));
            }
            out.push(boxes);
        }
        Observation { tracks, frames: out }
    }

    fn interpolated(frames: &[Vec<AgentBox>], dt_s: f64) -> Observation {
        // Per track, in first-appearance order: the first object and its samples (t, x, y, heading, vx, vy).
        struct Samples<'a> {
            first: &'a AgentBox,
            rows: Vec<[f64; 6]>,
        }
        let mut order: Vec<Samples> = Vec::new();
        let mut index: HashMap<&str, usize> = HashMap::new();
        for (k, frame) in frames.iter().enumerate() {
            let t = k as f64 * dt_s;
            for b in frame {
                let v = velocity_of(b);
                let row = [t, b.x, b.y, b.heading, v[0], v[1]];
                match index.get(b.id.as_str()) {
                    Some(&i) => order[i].rows.push(row),
                    None => {
                        index.insert(b.id.as_str(), order.len());
                        order.push(Samples { first: b, rows: vec![row] });
                    }
                }
            }
        }
        for s in &mut order {
            let mut h: Vec<f64> = s.rows.iter().map(|r| r[3]).collect();
            unwrap(&mut h);
            for (r, hv) in s.rows.iter_mut().zip(h) {
                r[3] = hv;
            }
        }

        let mut tracks: Vec<Option<Track>> = vec![None; order.len()];
        let mut out = Vec::with_capacity(NUM_OBSERVATION_FRAMES);
        for i in 0..NUM_OBSERVATION_FRAMES {
            let t = i as f64 * 0.1;
            let mut boxes = Vec::new();
            for (ti, s) in order.iter().enumerate() {
                let first = s.first;
                let start = s.rows[0][0];
                let end = s.rows[s.rows.len() - 1][0];
                let ob = if start == end {
                    observed(ti, first.x, first.y, first.heading, first.length, first.width, velocity_of(first))
                } else if start <= t && t <= end {
                    let st = interp_rows(&s.rows, t);
                    let heading = normalize_angle(st[2]);
                    let v = if first.kind.is_agent() { [st[3], st[4]] } else { [0.0, 0.0] };
                    observed(ti, st[0], st[1], heading, first.length, first.width, v)
                } else {
                    continue;
                };
                if tracks[ti].is_none() {
                    tracks[ti] = Some(Track {
                        token: first.id.clone(),
                        kind: first.kind,
                        first_velocity: ob.velocity,
                        first_heading: ob.heading,
                    });
                }
                boxes.push(ob);
            }
            out.push(boxes);
        }
        // Every track appears at least at its first keyframe time, which is a 0.1 s query time (k·0.5 = (5k)·0.1
        // up to rounding handled by the bracket); a track that never shows keeps its first object as identity.
        let tracks = tracks
            .into_iter()
            .zip(order.iter())
            .map(|(t, s)| {
                t.unwrap_or_else(|| Track {
                    token: s.first.id.clone(),
                    kind: s.first.kind,
                    first_velocity: velocity_of(s.first),
                    first_heading: s.first.heading,
                })
            })
            .collect();
        Observation { tracks, frames: out }
    }
}

/// scipy `interp1d` (linear, `axis=0`) of rows `[t, y0..y4]` at time `t`: returns the 5 interpolated values.
fn interp_rows(rows: &[[f64; 6]], t: f64) -> [f64; 5] {
    let n = rows.len();
    let pos = rows.partition_point(|r| r[0] < t);
    let hi = pos.clamp(1, n - 1);
    let lo = hi - 1;
    let dx = rows[hi][0] - rows[lo][0];
    let mut out = [0.0; 5];
    for k in 0..5 {
        let slope = (rows[hi][k + 1] - rows[lo][k + 1]) / dx;
        out[k] = slope * (t - rows[lo][0]) + rows[lo][k + 1];
    }
    out
}
