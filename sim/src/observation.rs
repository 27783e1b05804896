//! The scoring observation: 51 frames (t = 0 … 5 s at 0.1 s) of object boxes (spec §3.3).
//!
//! 10 Hz input is used as given. 2 Hz ground truth (11 keyframes) is interpolated as NAVSIM's metric caching does:
//! per track, linear `interp1d` of (x, y, unwrapped heading, vx, vy) over its own keyframe times
//! `k·0.5`, queried at `i·0.1` (so `15·0.1 = 1.5000000000000002` lies *after* a track ending at 1.5 s), with no
//! extrapolation; a track seen in exactly one keyframe keeps its original box in all 51 frames.
//! Every track's *first appearance* (`unique_objects`) supplies the type and velocity used for "stopped".
//!
//! A box's corners, bounding box and centroid (two `sin_cos`, and `normalize_angle`'s `sin_cos` and `atan2` for an
//! interpolated heading) are built on the box's first use: each box keeps what it is built from and a bound that
//! holds it for sure (its centre ± half its length plus half its width, padded for rounding), and the box searches
//! test the bound before they build the box, so only the boxes near some rollout are ever built — a few of a
//! scene's hundreds. A box is a function of what it is built from, so which query builds it (and on which thread)
//! never changes a number; boxes of a track that stands still share one build. An observation that serves dozens
//! of rollouts (a vocabulary) builds them all once, for an index of the boxes themselves ([`HOT_AFTER_QUERIES`]).

use crate::same_id::{same_id, IdKey};
use foldhash::{HashMap, HashMapExt};
use std::sync::OnceLock;

use crate::angle::{normalize_angle, unwrap};
use crate::built_after::BuiltAfter;
use crate::geometry::{Aabb, Point, Quad};
use crate::scenario::{AgentBox, AgentFrames, AgentKind};
use crate::NUM_OBSERVATION_FRAMES;

/// A track and its first appearance.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// The track's token, shared with its boxes.
    pub token: std::sync::Arc<str>,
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
    /// Per frame, its boxes in order: `(track, shape, bound)`.
    frames: Vec<Vec<Slot>>,
    /// Boxes given built ([`Observation::new`]), as given: frame by frame.
    built: Vec<Vec<ObservedBox>>,
    /// Boxes built on first use; boxes of a track with the same inputs in consecutive frames share one.
    lazy: Vec<LazyBox>,
    /// Each track's bounding box over all frames and its box in each frame ([`Observation::box_query`]), built
    /// once the observation has served a few rollouts.
    tracks_index: BuiltAfter<Option<TrackIndex>>,
    /// The same of the boxes themselves ([`HOT_AFTER_QUERIES`]).
    exact_index: BuiltAfter<Option<TrackIndex>>,
}

/// Box `i` of frame `f`: its track, the box itself (`built[f][shape]`, or `lazy[shape]` when `lazy`) and a
/// bounding box that holds the box's.
#[derive(Clone, Copy, Debug)]
struct Slot {
    track: usize,
    shape: usize,
    lazy: bool,
    bound: Aabb,
}

/// What a lazily built box is built from ([`observed`]'s inputs; the heading normalised first when `normalize`).
#[derive(Clone, Copy, Debug)]
struct BoxInputs {
    track: usize,
    x: f64,
    y: f64,
    heading: f64,
    normalize: bool,
    length: f64,
    width: f64,
    velocity: [f64; 2],
}

impl BoxInputs {
    fn build(&self) -> ObservedBox {
        let heading = if self.normalize { normalize_angle(self.heading) } else { self.heading };
        observed(self.track, self.x, self.y, heading, self.length, self.width, self.velocity)
    }

    /// The bits `build` depends on.
    fn key(&self) -> [u64; 8] {
        [
            self.x.to_bits(),
            self.y.to_bits(),
            self.heading.to_bits(),
            self.normalize as u64,
            self.length.to_bits(),
            self.width.to_bits(),
            self.velocity[0].to_bits(),
            self.velocity[1].to_bits(),
        ]
    }

    /// A box holding every corner (so the bounding box and the centroid) `build` can give: the centre ±
    /// (length + width) / 2. A corner is the centre plus `±l/2·cos ± w/2·cos'` (sines and cosines within [−1, 1]), so
    /// it lies within (l + w)/2 of the centre up to a few ulps of the products and of the centre; the padding
    /// (1e-9 of the half extent and 1e-12 of the coordinates) is many orders above that and above the rounding of
    /// the bound's own sums. Non-finite inputs give a bound that meets nothing or everything; the exact test decides.
    fn bound(&self) -> Aabb {
        let half = 0.5 * (self.length.abs() + self.width.abs());
        let r = half + half * 1e-9 + self.x.abs().max(self.y.abs()) * 1e-12 + 1e-12;
        Aabb { min: Point::new(self.x - r, self.y - r), max: Point::new(self.x + r, self.y + r) }
    }
}

/// A box built on first use from its inputs (on the heap: most boxes are never built, and the list of the
/// unbuilt ones stays small).
#[derive(Clone, Debug)]
struct LazyBox {
    inputs: BoxInputs,
    built: OnceLock<Box<ObservedBox>>,
}

impl LazyBox {
    #[inline]
    fn get(&self) -> &ObservedBox {
        self.built.get_or_init(|| Box::new(self.inputs.build()))
    }
}

/// Collects a lazily built observation: per track, the last shape and its inputs' bits, so a standing object's
/// boxes share one shape.
struct LazyFrames {
    frames: Vec<Vec<Slot>>,
    lazy: Vec<LazyBox>,
    last: Vec<Option<([u64; 8], usize, Aabb)>>,
}

impl LazyFrames {
    fn new(tracks: usize) -> LazyFrames {
        LazyFrames { frames: Vec::with_capacity(NUM_OBSERVATION_FRAMES), lazy: Vec::new(), last: vec![None; tracks] }
    }

    fn slot(&mut self, inputs: BoxInputs) -> Slot {
        let key = inputs.key();
        let track = inputs.track;
        if let Some((k, shape, bound)) = self.last[track] {
            if k == key {
                return Slot { track, shape, lazy: true, bound };
            }
        }
        let bound = inputs.bound();
        let shape = self.lazy.len();
        self.lazy.push(LazyBox { inputs, built: OnceLock::new() });
        self.last[track] = Some((key, shape, bound));
        Slot { track, shape, lazy: true, bound }
    }

    fn finish(self, tracks: Vec<Track>) -> Observation {
        Observation {
            tracks,
            frames: self.frames,
            built: Vec::new(),
            lazy: self.lazy,
            tracks_index: BuiltAfter::default(),
            exact_index: BuiltAfter::default(),
        }
    }
}

/// Queries (two per rollout: NC and TTC) answered by scanning before the track index is built.
pub const INDEX_AFTER_QUERIES: usize = 4;
/// Queries answered before the index of the boxes themselves replaces the index of their bounds: it builds every
/// box, which pays once a scene serves dozens of rollouts (a vocabulary), not a few.
pub const HOT_AFTER_QUERIES: usize = 64;
/// Most frame × track slots of an index (36 bytes each: 9.4 MB); an observation with more is scanned in full.
const MAX_INDEX_SLOTS: usize = 1 << 18;
/// Most candidate tracks a query keeps as a list; more, and every frame is scanned in full.
const MAX_CANDIDATE_TRACKS: usize = 64;

/// Frames per chunk of [`TrackIndex::chunk_aabb`].
const CHUNK_FRAMES: usize = 8;

/// Per track: a box holding all its boxes, and one holding its boxes in each chunk of [`CHUNK_FRAMES`] frames; per
/// frame and track: the index of the track's box, if any, and a box holding it. Made of the boxes' bounds (which
/// hold their bounding boxes), so that building it builds no box, or, for a hot observation, of the boxes'
/// bounding boxes themselves (every box built).
#[derive(Clone, Debug, Default)]
pub struct TrackIndex {
    /// Whether the boxes below are the boxes' bounding boxes (else their bounds).
    exact: bool,
    track_aabb: Vec<Aabb>,
    /// `chunk_aabb[chunk * tracks + track]`: the bounding box of the track's boxes in frames
    /// `chunk * CHUNK_FRAMES ..` (inverted, meeting nothing, when it has none there).
    chunk_aabb: Vec<Aabb>,
    /// `box_of[frame * tracks + track]`, `u32::MAX` when the track has no box in the frame (or several).
    box_of: Vec<u32>,
    /// Exact only: `slot_aabb[frame * tracks + track]`, that box's bounding box (the index of bounds reads the
    /// slots' own bounds, and so holds no more than the observation does).
    slot_aabb: Vec<Aabb>,
    /// Frames where some track has several boxes: scanned in full.
    irregular_frame: Vec<bool>,
}

impl TrackIndex {
    fn build(obs: &Observation, exact: bool) -> TrackIndex {
        let t = obs.tracks.len();
        let empty = Aabb {
            min: Point::new(f64::INFINITY, f64::INFINITY),
            max: Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        };
        let mut track_aabb = vec![empty; t];
        let mut chunk_aabb = vec![empty; obs.frames.len().div_ceil(CHUNK_FRAMES) * t];
        let mut box_of = vec![u32::MAX; obs.frames.len() * t];
        let mut slot_aabb = if exact { vec![empty; obs.frames.len() * t] } else { Vec::new() };
        let mut irregular_frame = vec![false; obs.frames.len()];
        for (f, frame) in obs.frames.iter().enumerate() {
            for (i, b) in frame.iter().enumerate() {
                let aabb = if exact { obs.shape(f, b).aabb } else { b.bound };
                if b.track >= t {
                    irregular_frame[f] = true;
                    continue;
                }
                for u in [&mut track_aabb[b.track], &mut chunk_aabb[f / CHUNK_FRAMES * t + b.track]] {
                    *u = u.union(&aabb);
                }
                let slot = &mut box_of[f * t + b.track];
                if *slot != u32::MAX {
                    irregular_frame[f] = true;
                }
                *slot = i as u32;
                if exact {
                    slot_aabb[f * t + b.track] = aabb;
                }
            }
        }
        TrackIndex { exact, track_aabb, chunk_aabb, box_of, slot_aabb, irregular_frame }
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
        let obs = self.observation;
        let frames = &obs.frames;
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
                // A box's bound (which holds its bounding box) is tested first, and only a box whose bound meets the
                // query is built for the exact test.
                match &self.candidates {
                    Some((index, _)) if !index.irregular_frame[f] => {
                        let t = index.track_aabb.len();
                        let first = near.len();
                        for &k in &chunk_tracks[..kept] {
                            let slot = f * t + k as usize;
                            let i = index.box_of[slot];
                            let meets = i != u32::MAX
                                && if index.exact {
                                    index.slot_aabb[slot].intersects(query)
                                } else {
                                    let b = &boxes[i as usize];
                                    b.bound.intersects(query) && obs.shape(f, b).aabb.intersects(query)
                                };
                            if meets {
                                near.push(i as usize);
                            }
                        }
                        near[first..].sort_unstable();
                    }
                    _ => near.extend((0..boxes.len()).filter(|&i| {
                        boxes[i].bound.intersects(query) && obs.shape(f, &boxes[i]).aabb.intersects(query)
                    })),
                }
            }
        }
        start.push(near.len());
    }
}

impl Observation {
    /// An observation of these tracks and frames of built boxes.
    pub fn new(tracks: Vec<Track>, frames: Vec<Vec<ObservedBox>>) -> Observation {
        let slots = frames
            .iter()
            .map(|frame| {
                let slot =
                    |(i, b): (usize, &ObservedBox)| Slot { track: b.track, shape: i, lazy: false, bound: b.aabb };
                frame.iter().enumerate().map(slot).collect()
            })
            .collect();
        Observation {
            tracks,
            frames: slots,
            built: frames,
            lazy: Vec::new(),
            tracks_index: BuiltAfter::default(),
            exact_index: BuiltAfter::default(),
        }
    }

    /// Number of frames.
    pub fn num_frames(&self) -> usize {
        self.frames.len()
    }

    /// Number of boxes in frame `f` (0 past the last frame).
    pub fn frame_len(&self, f: usize) -> usize {
        self.frames.get(f).map_or(0, Vec::len)
    }

    /// Box `i` of frame `f`, built on first use; `None` past the frame's boxes.
    #[inline]
    pub fn get(&self, f: usize, i: usize) -> Option<&ObservedBox> {
        self.frames.get(f).and_then(|frame| frame.get(i)).map(|b| self.shape(f, b))
    }

    /// The boxes of frame `f` in order (none past the last frame), each built on first use.
    pub fn frame(&self, f: usize) -> impl ExactSizeIterator<Item = &ObservedBox> + '_ {
        self.frames.get(f).map_or(&[][..], Vec::as_slice).iter().map(move |b| self.shape(f, b))
    }

    /// The track of box `i` of frame `f` (without building the box).
    pub fn track_of(&self, f: usize, i: usize) -> Option<usize> {
        self.frames.get(f).and_then(|frame| frame.get(i)).map(|b| b.track)
    }

    #[inline]
    fn shape(&self, f: usize, b: &Slot) -> &ObservedBox {
        // Slots index their observation's boxes: both are made together and never changed.
        if b.lazy {
            self.lazy[b.shape].get()
        } else {
            &self.built[f][b.shape]
        }
    }

    /// The box search of one metric of one rollout whose every query box lies inside `sweep` (see
    /// [`BoxQuery::boxes_meeting_each`]). Once the observation has answered [`INDEX_AFTER_QUERIES`] such requests, it
    /// keeps only the tracks whose boxes ever meet `sweep`, and a query visits those tracks' boxes alone; after
    /// [`HOT_AFTER_QUERIES`], with every box built.
    pub fn box_query(&self, sweep: &Aabb) -> BoxQuery<'_> {
        // An observation too large for the index (frames × tracks above MAX_INDEX_SLOTS) is always scanned.
        let small = self.frames.len().saturating_mul(self.tracks.len()) <= MAX_INDEX_SLOTS;
        let exact = self.exact_index.get_after(HOT_AFTER_QUERIES, || small.then(|| TrackIndex::build(self, true)));
        let index = exact.and_then(Option::as_ref).or_else(|| {
            let build = || small.then(|| TrackIndex::build(self, false));
            self.tracks_index.get_after(INDEX_AFTER_QUERIES, build).and_then(Option::as_ref)
        });
        let candidates = index.and_then(|index| {
            let tracks: Vec<u32> = (0..index.track_aabb.len() as u32)
                .filter(|&c| index.track_aabb[c as usize].intersects(sweep))
                .collect();
            (tracks.len() <= MAX_CANDIDATE_TRACKS).then_some((index, tracks))
        });
        BoxQuery { observation: self, candidates }
    }
}

/// The box of a track at `(x, y)` with this heading and size: corners from `heading.sin_cos()` and
/// `(heading + π/2).sin_cos()` ([`Quad::from_center_turned`]), their bounding box and GEOS centroid.
fn observed(track: usize, x: f64, y: f64, heading: f64, length: f64, width: f64, velocity: [f64; 2]) -> ObservedBox {
    let sc = heading.sin_cos();
    let turned = (heading + std::f64::consts::FRAC_PI_2).sin_cos();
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
        let mut index: HashMap<IdKey, usize> = HashMap::new();
        let mut tracks: Vec<Track> = Vec::new();
        let mut out = LazyFrames::new(0);
        out.lazy.reserve(frames.iter().map(Vec::len).sum());
        // Frames usually list the same tracks in the same order: the track at the same place in the previous
        // frame is tried first (a string comparison), the hash map only when it is another one.
        let mut previous: Vec<usize> = Vec::new();
        for frame in frames {
            let mut boxes = Vec::with_capacity(frame.len());
            let mut current = Vec::with_capacity(frame.len());
            for (j, b) in frame.iter().enumerate() {
                let same_place = previous.get(j).copied().filter(|&ti| same_id(&tracks[ti].token, &b.id));
                let ti = same_place.unwrap_or_else(|| {
                    *index.entry(IdKey(&b.id)).or_insert_with(|| {
                        tracks.push(Track {
                            token: b.id.clone(),
                            kind: b.kind,
                            first_velocity: velocity_of(b),
                            first_heading: b.heading,
                        });
                        out.last.push(None);
                        tracks.len() - 1
                    })
                });
                current.push(ti);
                boxes.push(out.slot(BoxInputs {
                    track: ti,
                    x: b.x,
                    y: b.y,
                    heading: b.heading,
                    normalize: false,
                    length: b.length,
                    width: b.width,
                    velocity: velocity_of(b),
                }));
            }
            previous = current;
            out.frames.push(boxes);
        }
        out.finish(tracks)
    }

    fn interpolated(frames: &[Vec<AgentBox>], dt_s: f64) -> Observation {
        // Per track, in first-appearance order: the first object and its samples (t, x, y, heading, vx, vy).
        struct Samples<'a> {
            first: &'a AgentBox,
            rows: Vec<[f64; 6]>,
        }
        let mut order: Vec<Samples> = Vec::new();
        let mut index: HashMap<IdKey, usize> = HashMap::new();
        // Frames usually list the same tracks in the same order: the track at the same place in the previous
        // frame is tried first (one id comparison), the hash map only when it is another one.
        let mut previous: Vec<usize> = Vec::new();
        let mut current: Vec<usize> = Vec::new();
        for (k, frame) in frames.iter().enumerate() {
            let t = k as f64 * dt_s;
            current.clear();
            for (j, b) in frame.iter().enumerate() {
                let v = velocity_of(b);
                let row = [t, b.x, b.y, b.heading, v[0], v[1]];
                let same_place = previous.get(j).copied().filter(|&i| same_id(&order[i].first.id, &b.id));
                let i = match same_place.or_else(|| index.get(&IdKey(&b.id)).copied()) {
                    Some(i) => {
                        order[i].rows.push(row);
                        i
                    }
                    None => {
                        index.insert(IdKey(&b.id), order.len());
                        let mut rows = Vec::with_capacity(frames.len());
                        rows.push(row);
                        order.push(Samples { first: b, rows });
                        order.len() - 1
                    }
                };
                current.push(i);
            }
            std::mem::swap(&mut previous, &mut current);
        }
        for s in &mut order {
            let mut h: Vec<f64> = s.rows.iter().map(|r| r[3]).collect();
            unwrap(&mut h);
            for (r, hv) in s.rows.iter_mut().zip(h) {
                r[3] = hv;
            }
        }

        let mut tracks: Vec<Option<Track>> = vec![None; order.len()];
        let mut out = LazyFrames::new(order.len());
        // Room for every box (fewer are made when standing objects share one), so the list is filled without
        // regrowing.
        // Each track's first and last keyframe times.
        let spans: Vec<(f64, f64)> = order.iter().map(|s| (s.rows[0][0], s.rows[s.rows.len() - 1][0])).collect();
        let query_times = || (0..NUM_OBSERVATION_FRAMES).map(|i| i as f64 * 0.1);
        let most: usize = spans
            .iter()
            .map(|&(start, end)| {
                if start == end {
                    1 // the same box in every frame
                } else {
                    query_times().filter(|&t| start <= t && t <= end).count()
                }
            })
            .sum();
        out.lazy.reserve(most);
        let mut cursors = vec![RowsCursor::default(); order.len()];
        for i in 0..NUM_OBSERVATION_FRAMES {
            let t = i as f64 * 0.1;
            // At most one box a track (without the capacity, each frame's vector grew and was copied ~7 times).
            let mut boxes = Vec::with_capacity(order.len());
            for (ti, s) in order.iter().enumerate() {
                let first = s.first;
                let (start, end) = spans[ti];
                // A track seen once keeps its box as given; an interpolated heading is normalised when built.
                let (x, y, heading, normalize, velocity) = if start == end {
                    (first.x, first.y, first.heading, false, velocity_of(first))
                } else if start <= t && t <= end {
                    let st = cursors[ti].at(&s.rows, t);
                    let v = if first.kind.is_agent() { [st[3], st[4]] } else { [0.0, 0.0] };
                    (st[0], st[1], st[2], true, v)
                } else {
                    continue;
                };
                if tracks[ti].is_none() {
                    // The first box's heading as its box has it (normalised when interpolated).
                    let first_heading = if normalize { normalize_angle(heading) } else { heading };
                    tracks[ti] = Some(Track {
                        token: first.id.clone(),
                        kind: first.kind,
                        first_velocity: velocity,
                        first_heading,
                    });
                }
                let (length, width) = (first.length, first.width);
                boxes.push(out.slot(BoxInputs { track: ti, x, y, heading, normalize, length, width, velocity }));
            }
            out.frames.push(boxes);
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
        out.finish(tracks)
    }
}

/// [`interp_rows`] at increasing times: the bracket walks on from the previous query, and a segment's slopes are
/// computed once for all the queries inside it (the same operations on the same operands, so the same bits).
#[derive(Clone, Copy, Debug, Default)]
struct RowsCursor {
    /// The first row not before the last query time (`partition_point` of it).
    pos: usize,
    /// The upper row of the segment whose slopes are held (0: none yet).
    segment: usize,
    slopes: [f64; 5],
}

impl RowsCursor {
    /// `interp_rows(rows, t)`, for rows in increasing time and `t` not below the previous query's.
    fn at(&mut self, rows: &[[f64; 6]], t: f64) -> [f64; 5] {
        let n = rows.len();
        while self.pos < n && rows[self.pos][0] < t {
            self.pos += 1;
        }
        let hi = self.pos.clamp(1, n - 1);
        let lo = hi - 1;
        if self.segment != hi {
            let dx = rows[hi][0] - rows[lo][0];
            for k in 0..5 {
                self.slopes[k] = (rows[hi][k + 1] - rows[lo][k + 1]) / dx;
            }
            self.segment = hi;
        }
        let mut out = [0.0; 5];
        for k in 0..5 {
            out[k] = self.slopes[k] * (t - rows[lo][0]) + rows[lo][k + 1];
        }
        out
    }
}

/// scipy `interp1d` (linear, `axis=0`) of rows `[t, y0..y4]` at time `t`: returns the 5 interpolated values
/// ([`RowsCursor`] computes it at increasing times).
#[cfg(test)]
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

    /// The cursor's values at increasing times are `interp_rows`'s, bit for bit: before, at and between the rows'
    /// times and past the last, for rows of 2 to 11 times at 0.5 s (and uneven ones), at the 51 query times.
    #[test]
    fn the_rows_cursor_gives_the_bits_of_interp_rows() {
        let mut rng = crate::rng::SplitMix64::new(11);
        for case in 0..3000 {
            let n = 2 + case % 10;
            let first = (case / 10) % 6;
            let mut t0 = first as f64 * 0.5;
            let rows: Vec<[f64; 6]> = (0..n)
                .map(|_| {
                    let row = std::array::from_fn(|k| if k == 0 { t0 } else { (rng.next_f64() - 0.5) * 1e3 });
                    t0 += if case % 7 == 0 { 0.1 + rng.next_f64() } else { 0.5 };
                    row
                })
                .collect();
            let mut cursor = RowsCursor::default();
            for i in 0..NUM_OBSERVATION_FRAMES {
                let t = i as f64 * 0.1;
                let (a, b) = (cursor.at(&rows, t), interp_rows(&rows, t));
                assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "case {case}, t {t}");
            }
        }
    }

    /// A box built on first use is the box built at once, and its bound holds its corners, bounding box and
    /// centroid, at UTM-sized and at the largest coordinates a scene may have.
    #[test]
    fn lazily_built_boxes_are_the_eager_ones_inside_their_bounds() {
        let mut rng = crate::rng::SplitMix64::new(7u64);
        let mut next = || rng.next_f64();
        for k in 0..20_000 {
            let scale = [1.0, 1e6, 1e9][k % 3];
            let inputs = BoxInputs {
                track: k % 7,
                x: (next() - 0.5) * 2.0 * scale,
                y: (next() - 0.5) * 2.0 * scale,
                heading: (next() - 0.5) * 40.0,
                normalize: k % 2 == 0,
                length: next() * 30.0,
                width: if k % 5 == 0 { 0.0 } else { next() * 5.0 },
                velocity: [next(), -next()],
            };
            let lazy = inputs.build();
            let heading = if inputs.normalize { normalize_angle(inputs.heading) } else { inputs.heading };
            let eager =
                observed(inputs.track, inputs.x, inputs.y, heading, inputs.length, inputs.width, inputs.velocity);
            assert_eq!(lazy, eager);
            assert_eq!(
                lazy.quad.corners,
                Quad::from_center(&lazy.center, heading, inputs.length, inputs.width).corners
            );
            let bound = inputs.bound();
            for p in lazy.quad.corners.iter().chain([&lazy.centroid, &lazy.aabb.min, &lazy.aabb.max]) {
                assert!(bound.contains_point(p), "box {k}: {p:?} outside {bound:?}");
            }
        }
    }

    /// Boxes of a standing object share one build; a moved box is built anew.
    #[test]
    fn standing_boxes_share_their_build() {
        let agent = |x: f64| AgentBox {
            id: "a".into(),
            kind: crate::scenario::AgentKind::Vehicle,
            x,
            y: 2.0,
            heading: 0.25,
            length: 4.0,
            width: 2.0,
            height: 1.5,
            vx: 0.0,
            vy: 0.0,
        };
        let frames: Vec<Vec<AgentBox>> =
            (0..NUM_OBSERVATION_FRAMES).map(|f| vec![agent(if f < 30 { 1.0 } else { 1.5 })]).collect();
        let obs = Observation::build(&AgentFrames { dt_s: 0.1, frames });
        assert_eq!(obs.lazy.len(), 2);
        assert_eq!(obs.num_frames(), NUM_OBSERVATION_FRAMES);
        assert_eq!(obs.get(0, 0), obs.get(29, 0));
        assert_ne!(obs.get(29, 0), obs.get(30, 0));
        assert_eq!(obs.get(30, 0).map(|b| b.center.x), Some(1.5));
        assert!(obs.get(0, 1).is_none() && obs.get(51, 0).is_none() && obs.frame_len(51) == 0);
        assert_eq!(obs.frame(3).count(), 1);
    }

    #[test]
    fn the_ordered_search_finds_what_a_full_scan_finds() {
        // Boxes given built, and the same boxes built on first use from agent frames.
        for lazy in [false, true] {
            ordered_search_matches_scan(lazy);
        }
    }

    fn ordered_search_matches_scan(lazy: bool) {
        let mut seed = 41u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let agents: Vec<Vec<AgentBox>> = (0..51)
            .map(|f| {
                (0..(f % 40))
                    .map(|i| AgentBox {
                        id: format!("t{i}").into(),
                        kind: crate::scenario::AgentKind::Vehicle,
                        x: 5e5 + next() * 200.0,
                        y: 4e6 + next() * 200.0,
                        heading: next() * 6.3,
                        length: 0.5 + next() * 15.0,
                        width: 0.5 + next() * 3.0,
                        height: 1.5,
                        vx: 0.0,
                        vy: 0.0,
                    })
                    .collect()
            })
            .collect();
        let frames: Vec<Vec<ObservedBox>> = agents
            .iter()
            .map(|f| {
                f.iter()
                    .enumerate()
                    .map(|(i, b)| observed(i, b.x, b.y, b.heading, b.length, b.width, [0.0, 0.0]))
                    .collect()
            })
            .collect();
        let tracks: Vec<Track> = (0..40)
            .map(|i| Track {
                token: format!("t{i}").into(),
                kind: crate::scenario::AgentKind::Vehicle,
                first_velocity: [0.0, 0.0],
                first_heading: 0.0,
            })
            .collect();
        let obs = if lazy {
            let obs = Observation::build(&AgentFrames { dt_s: 0.1, frames: agents });
            assert!(obs.tracks.iter().zip(&tracks).all(|(a, b)| a.token == b.token));
            obs
        } else {
            Observation::new(tracks, frames)
        };
        let scan = |f: usize, aabb: &Aabb| -> Vec<usize> {
            obs.frame(f).enumerate().filter(|(_, b)| b.aabb.intersects(aabb)).map(|(i, _)| i).collect()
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
