//! The scoring observation: 51 frames (t = 0 … 5 s at 0.1 s) of object boxes (spec §3.3).
//!
//! 10 Hz input is used as given. 2 Hz ground truth (11 keyframes) is interpolated as NAVSIM's metric caching does:
//! per track, linear `interp1d` of (x, y, unwrapped heading, vx, vy) over its own keyframe times
//! `k·0.5`, queried at `i·0.1` (so `15·0.1 = 1.5000000000000002` lies *after* a track ending at 1.5 s), with no
//! extrapolation; a track seen in exactly one keyframe keeps its original box in all 51 frames.
//! Every track's *first appearance* (`unique_objects`) supplies the type and velocity used for "stopped".

use std::collections::HashMap;

use crate::angle::{normalize_angle, unwrap};
use crate::built_after::BuiltAfter;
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
    /// `quad.aabb()` (the box searches and the metrics rely on it, skipping the bounding-box test they already did).
    pub aabb: Aabb,
    /// GEOS centroid of the box polygon.
    pub centroid: Point,
}

/// The 51-frame observation.
#[derive(Clone, Debug, Default)]
pub struct Observation {
    pub tracks: Vec<Track>,
    pub frames: Vec<Vec<ObservedBox>>,
    /// Each track's bounding box over all frames and its box in each frame ([`Observation::box_query`]), built
    /// once the observation has served a few rollouts.
    tracks_index: BuiltAfter<Option<TrackIndex>>,
}

/// Queries (two per rollout: NC and TTC) answered by scanning before the track index is built.
pub const INDEX_AFTER_QUERIES: usize = 4;
/// Most frame × track slots of the index (16 MB); an observation with more is scanned in full.
const MAX_INDEX_SLOTS: usize = 1 << 22;
/// Most candidate tracks a query keeps as a list; more, and every frame is scanned in full.
const MAX_CANDIDATE_TRACKS: usize = 64;

/// Frames per chunk of [`TrackIndex::chunk_aabb`].
const CHUNK_FRAMES: usize = 8;

/// Per track: the bounding box of all its boxes, and of its boxes in each chunk of [`CHUNK_FRAMES`] frames; per
/// frame and track: the index of the track's box, if any.
#[derive(Clone, Debug, Default)]
pub struct TrackIndex {
    track_aabb: Vec<Aabb>,
    /// `chunk_aabb[chunk * tracks + track]`: the bounding box of the track's boxes in frames
    /// `chunk * CHUNK_FRAMES ..` (inverted, meeting nothing, when it has none there).
    chunk_aabb: Vec<Aabb>,
    /// `box_of[frame * tracks + track]`, `u32::MAX` when the track has no box in the frame (or several).
    box_of: Vec<u32>,
    /// Frames where some track has several boxes: scanned in full.
    irregular_frame: Vec<bool>,
}

impl TrackIndex {
    fn build(obs: &Observation) -> TrackIndex {
        let t = obs.tracks.len();
        let empty = Aabb {
            min: Point::new(f64::INFINITY, f64::INFINITY),
            max: Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        };
        let mut track_aabb = vec![empty; t];
        let mut chunk_aabb = vec![empty; obs.frames.len().div_ceil(CHUNK_FRAMES) * t];
        let mut box_of = vec![u32::MAX; obs.frames.len() * t];
        let mut irregular_frame = vec![false; obs.frames.len()];
        for (f, frame) in obs.frames.iter().enumerate() {
            for (i, b) in frame.iter().enumerate() {
                if b.track >= t {
                    irregular_frame[f] = true;
                    continue;
                }
                for u in [&mut track_aabb[b.track], &mut chunk_aabb[f / CHUNK_FRAMES * t + b.track]] {
                    *u = u.union(&b.aabb);
                }
                let slot = &mut box_of[f * t + b.track];
                if *slot != u32::MAX {
                    irregular_frame[f] = true;
                }
                *slot = i as u32;
            }
        }
        TrackIndex { track_aabb, chunk_aabb, box_of, irregular_frame }
    }
}

/// A rollout's view of the observation's boxes: which boxes of a frame may meet a query box.
#[derive(Clone, Debug)]
pub struct BoxQuery<'a> {
    observation: &'a Observation,
    /// With the index: the tracks whose boxes ever meet the rollout's sweep, ascending.
    candidates: Option<(&'a TrackIndex, Vec<u32>)>,
}

impl BoxQuery<'_> {
    /// For each frame f with a query box `queries[f]`, the indices (ascending, so in frame order) of the boxes of
    /// frame f whose bounding box meets it: frame f's are `near[start[f]..start[f + 1]]` (both cleared first;
    /// `start` gets `queries.len() + 1` entries, an empty range for a frame without a query or past the last
    /// frame). The same sets as testing every box's `aabb.intersects(query)`, provided every query lies within the
    /// sweep the query was made for.
    ///
    /// With the index, the frames go a chunk of [`CHUNK_FRAMES`] at a time: of the sweep's tracks, only those whose
    /// boxes in the chunk's frames meet the union of the chunk's queries are visited (a box meeting a query lies
    /// in its track's chunk box, the query in the union).
    pub fn boxes_meeting_each(&self, queries: &[Option<Aabb>], near: &mut Vec<usize>, start: &mut Vec<usize>) {
        near.clear();
        start.clear();
        // Room for a few boxes a frame, so that the usual search grows `near` once at most.
        near.reserve(4 * queries.len());
        start.reserve(queries.len() + 1);
        let frames = &self.observation.frames;
        // The chunk's tracks are `chunk_tracks[..kept]` (a query keeps at most MAX_CANDIDATE_TRACKS tracks).
        let mut chunk_tracks = [0u32; MAX_CANDIDATE_TRACKS];
        for (c, chunk) in queries.chunks(CHUNK_FRAMES).enumerate() {
            let mut kept = 0;
            if let Some((index, tracks)) = &self.candidates {
                let t = index.track_aabb.len();
                // A chunk past the last frame has no boxes (and no chunk boxes).
                let chunk_aabb = index.chunk_aabb.get(c * t..(c + 1) * t);
                let union = chunk.iter().flatten().copied().reduce(|a, b| a.union(&b));
                if let (Some(chunk_aabb), Some(u)) = (chunk_aabb, union) {
                    for &k in tracks {
                        if chunk_aabb[k as usize].intersects(&u) {
                            chunk_tracks[kept] = k;
                            kept += 1;
                        }
                    }
                }
            }
            for (j, query) in chunk.iter().enumerate() {
                let f = c * CHUNK_FRAMES + j;
                start.push(near.len());
                let (Some(query), Some(boxes)) = (query, frames.get(f)) else { continue };
                match &self.candidates {
                    Some((index, _)) if !index.irregular_frame[f] => {
                        let t = index.track_aabb.len();
                        let first = near.len();
                        for &k in &chunk_tracks[..kept] {
                            let i = index.box_of[f * t + k as usize];
                            if i != u32::MAX && boxes[i as usize].aabb.intersects(query) {
                                near.push(i as usize);
                            }
                        }
                        near[first..].sort_unstable();
                    }
                    _ => near.extend((0..boxes.len()).filter(|&i| boxes[i].aabb.intersects(query))),
                }
            }
        }
        start.push(near.len());
    }
}

impl Observation {
    /// An observation of these tracks and frames.
    pub fn new(tracks: Vec<Track>, frames: Vec<Vec<ObservedBox>>) -> Observation {
        Observation { tracks, frames, tracks_index: BuiltAfter::default() }
    }

    /// The box search of one metric of one rollout whose every query box lies inside `sweep` (see
    /// [`BoxQuery::boxes_meeting_each`]). Once the observation has answered [`INDEX_AFTER_QUERIES`] such requests, it
    /// keeps only the tracks whose boxes ever meet `sweep`, and a query visits those tracks' boxes alone.
    pub fn box_query(&self, sweep: &Aabb) -> BoxQuery<'_> {
        // An observation too large for the index (frames × tracks above MAX_INDEX_SLOTS) is always scanned.
        let build = || {
            (self.frames.len().saturating_mul(self.tracks.len()) <= MAX_INDEX_SLOTS).then(|| TrackIndex::build(self))
        };
        let index = self.tracks_index.get_after(INDEX_AFTER_QUERIES, build).and_then(Option::as_ref);
        let candidates = index.and_then(|index| {
            let tracks: Vec<u32> = (0..index.track_aabb.len() as u32)
                .filter(|&c| index.track_aabb[c as usize].intersects(sweep))
                .collect();
            (tracks.len() <= MAX_CANDIDATE_TRACKS).then_some((index, tracks))
        });
        BoxQuery { observation: self, candidates }
    }
}

/// A track's last heading (its bits) with `heading.sin_cos()` and `(heading + π/2).sin_cos()`: most tracks keep
/// their heading from one frame to the next (standing objects, vehicles on a straight), and the corners of a box
/// are a function of these two pairs ([`Quad::from_center_turned`]), so reusing them gives the same bits.
type HeadingTrig = Option<(u64, (f64, f64), (f64, f64))>;

#[allow(clippy::too_many_arguments)]
fn observed(
    track: usize,
    x: f64,
    y: f64,
    heading: f64,
    length: f64,
    width: f64,
    velocity: [f64; 2],
    trig: &mut HeadingTrig,
) -> ObservedBox {
    let (sc, turned) = match *trig {
        Some((bits, sc, turned)) if bits == heading.to_bits() => (sc, turned),
        _ => {
            let sc = heading.sin_cos();
            let turned = (heading + std::f64::consts::FRAC_PI_2).sin_cos();
            *trig = Some((heading.to_bits(), sc, turned));
            (sc, turned)
        }
    };
    let center = Point::new(x, y);
    let quad = Quad::from_center_turned(&center, sc, turned, length, width);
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
        let mut tracks: Vec<Track> = Vec::new();
        let mut trig: Vec<HeadingTrig> = Vec::new();
        let mut out = Vec::with_capacity(frames.len());
        // Frames usually list the same tracks in the same order: the track at the same place in the previous
        // frame is tried first (a string comparison), the hash map only when it is another one.
        let mut previous: Vec<usize> = Vec::new();
        for frame in frames {
            let mut boxes = Vec::with_capacity(frame.len());
            let mut current = Vec::with_capacity(frame.len());
            for (j, b) in frame.iter().enumerate() {
                let same_place = previous.get(j).copied().filter(|&ti| tracks[ti].token == b.id);
                let ti = same_place.unwrap_or_else(|| {
                    *index.entry(b.id.as_str()).or_insert_with(|| {
                        tracks.push(Track {
                            token: b.id.clone(),
                            kind: b.kind,
                            first_velocity: velocity_of(b),
                            first_heading: b.heading,
                        });
                        trig.push(None);
                        tracks.len() - 1
                    })
                });
                current.push(ti);
                boxes.push(observed(ti, b.x, b.y, b.heading, b.length, b.width, velocity_of(b), &mut trig[ti]));
            }
            previous = current;
            out.push(boxes);
        }
        Observation::new(tracks, out)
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
        // Per track, the last box built and the bits of its inputs: a standing object's next box has the same
        // inputs, and `observed` is a function of them, so the copy is the box it would build.
        let mut last: Vec<Option<([u64; 5], ObservedBox)>> = vec![None; order.len()];
        let mut trig: Vec<HeadingTrig> = vec![None; order.len()];
        // Per track, the last interpolated heading (bits) and its normalised value: a function of it.
        let mut normalized: Vec<Option<(u64, f64)>> = vec![None; order.len()];
        let mut out = Vec::with_capacity(NUM_OBSERVATION_FRAMES);
        for i in 0..NUM_OBSERVATION_FRAMES {
            let t = i as f64 * 0.1;
            // At most one box a track (without the capacity, each frame's vector grew and was copied ~7 times).
            let mut boxes = Vec::with_capacity(order.len());
            for (ti, s) in order.iter().enumerate() {
                let first = s.first;
                let start = s.rows[0][0];
                let end = s.rows[s.rows.len() - 1][0];
                let (x, y, heading, v) = if start == end {
                    (first.x, first.y, first.heading, velocity_of(first))
                } else if start <= t && t <= end {
                    let st = interp_rows(&s.rows, t);
                    let heading = match normalized[ti] {
                        Some((bits, h)) if bits == st[2].to_bits() => h,
                        _ => {
                            let h = normalize_angle(st[2]);
                            normalized[ti] = Some((st[2].to_bits(), h));
                            h
                        }
                    };
                    let v = if first.kind.is_agent() { [st[3], st[4]] } else { [0.0, 0.0] };
                    (st[0], st[1], heading, v)
                } else {
                    continue;
                };
                let key = [x.to_bits(), y.to_bits(), heading.to_bits(), v[0].to_bits(), v[1].to_bits()];
                let ob = match &last[ti] {
                    Some((k, ob)) if *k == key => ob.clone(),
                    _ => {
                        let ob = observed(ti, x, y, heading, first.length, first.width, v, &mut trig[ti]);
                        last[ti] = Some((key, ob.clone()));
                        ob
                    }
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
        Observation::new(tracks, out)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A box built with a track's remembered heading trigonometry is the box built from scratch, bit for bit.
    #[test]
    fn remembered_heading_trigonometry_gives_the_same_boxes() {
        let mut trig = None;
        for (k, heading) in [0.3, 0.3, -2.9, -2.9, 0.3, 1e-17, 1e-17].into_iter().enumerate() {
            let (x, y) = (664_000.5 + k as f64, 3_997_000.25 - k as f64);
            let remembered = observed(0, x, y, heading, 4.7, 1.9, [1.0, 0.0], &mut trig);
            let fresh = observed(0, x, y, heading, 4.7, 1.9, [1.0, 0.0], &mut None);
            assert_eq!(remembered.quad.corners, fresh.quad.corners);
            assert_eq!(remembered.centroid, fresh.centroid);
            let direct = Quad::from_center(&Point::new(x, y), heading, 4.7, 1.9);
            assert_eq!(remembered.quad.corners, direct.corners);
        }
    }

    #[test]
    fn the_ordered_search_finds_what_a_full_scan_finds() {
        let mut seed = 41u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let frames: Vec<Vec<ObservedBox>> = (0..51)
            .map(|f| {
                (0..(f % 40))
                    .map(|i| {
                        let (x, y) = (5e5 + next() * 200.0, 4e6 + next() * 200.0);
                        observed(i, x, y, next() * 6.3, 0.5 + next() * 15.0, 0.5 + next() * 3.0, [0.0, 0.0], &mut None)
                    })
                    .collect()
            })
            .collect();
        let tracks: Vec<Track> = (0..40)
            .map(|i| Track {
                token: format!("t{i}"),
                kind: crate::scenario::AgentKind::Vehicle,
                first_velocity: [0.0, 0.0],
                first_heading: 0.0,
            })
            .collect();
        let obs = Observation::new(tracks, frames);
        let scan = |f: usize, aabb: &Aabb| -> Vec<usize> {
            obs.frames
                .get(f)
                .map(|b| (0..b.len()).filter(|&i| b[i].aabb.intersects(aabb)).collect())
                .unwrap_or_default()
        };
        let (mut near, mut start) = (Vec::new(), Vec::new());
        let sweep = Aabb { min: Point::new(5e5 - 20.0, 4e6 - 20.0), max: Point::new(5e5 + 230.0, 4e6 + 230.0) };
        for q in 0..200 {
            let query = obs.box_query(&sweep);
            assert_eq!(query.candidates.is_some(), q >= INDEX_AFTER_QUERIES);
            // 52 frames (one past the last) or 70 (chunks past the last), some without a query.
            let queries: Vec<Option<Aabb>> = (0..if q % 2 == 0 { 52 } else { 70 })
                .map(|_| {
                    let (x, y) = (5e5 + next() * 220.0 - 10.0, 4e6 + next() * 220.0 - 10.0);
                    let aabb = Aabb { min: Point::new(x, y), max: Point::new(x + next() * 8.0, y + next() * 8.0) };
                    (next() < 0.8).then_some(aabb)
                })
                .collect();
            query.boxes_meeting_each(&queries, &mut near, &mut start);
            assert_eq!(start.len(), queries.len() + 1);
            for (f, aabb) in queries.iter().enumerate() {
                let want = aabb.map(|a| scan(f, &a)).unwrap_or_default();
                assert_eq!(near[start[f]..start[f + 1]], want[..], "query {q}, frame {f}");
            }
        }
        // A narrow sweep: few candidate tracks, queries inside it, moving across it (each chunk of frames meets
        // only some of them).
        let sweep = Aabb { min: Point::new(5e5 + 50.0, 4e6 + 50.0), max: Point::new(5e5 + 70.0, 4e6 + 70.0) };
        let query = obs.box_query(&sweep);
        assert!(query.candidates.as_ref().is_some_and(|(_, c)| c.len() < 40));
        let queries: Vec<Option<Aabb>> = (0..51)
            .map(|f| {
                let (x, y) = (5e5 + 50.0 + 0.24 * f as f64, 4e6 + 50.0 + next() * 12.0);
                Some(Aabb { min: Point::new(x, y), max: Point::new(x + next() * 8.0, y + next() * 8.0) })
            })
            .collect();
        query.boxes_meeting_each(&queries, &mut near, &mut start);
        for (f, aabb) in queries.iter().enumerate() {
            assert_eq!(near[start[f]..start[f + 1]], scan(f, &aabb.expect("every frame"))[..], "frame {f}");
        }
    }
}
