//! A prepared scene as stored data ([`PreparedParts`]): what scene preparation's searches found — the corrected
//! route, its lanes, which map objects the drivable map holds, the starting lane and the discrete centerline — as
//! indices into the scene's own map and the centerline's numbers, so that the prepared-scene cache rebuilds a
//! [`PreparedScene`] without searching again ([`PreparedParts::rebuild`]).
//!
//! * **Taken** by [`prepare_with_parts`](crate::prepare::prepare_with_parts) from the searches themselves, so for
//!   the same scene [`PreparedParts::rebuild`] gives the prepared scene bit for bit: the drivable map's polygons are
//!   the map's own, cloned in the stored order; the on-route flags follow from the stored lanes as in `prepare`;
//!   the centerline's polyline is made from its stored poses as in `prepare`.
//! * **Not stored**: the 51-frame observation, which is rebuilt from the scene's agent frames (stored, it would be
//!   five times the size of those frames, and reading it back would cost about what interpolating costs).
//! * **Checked** before use ([`PreparedParts::check`]): every index against the map (a lane inside its roadblock,
//!   no roadblock connector as a roadblock entry), no route roadblock, route lane or drivable-map object twice (so
//!   the rebuilt map is never larger than the map), every centerline number finite and within the scene format's
//!   bounds, at least two centerline poses. Parts that were damaged or edited therefore give an error, never a
//!   panic or a non-finite number; parts that pass describe a scene the scorer can take, whatever their values.

use serde::{Deserialize, Serialize};

use crate::drivable_map::{DrivableMap, DrivableSource};
use crate::geometry::{Point, Polyline};
use crate::map::{LaneRef, Map};
use crate::observation::Observation;
use crate::prepare::{Centerline, PreparedScene};
use crate::scenario::Scenario;
use crate::state::Pose2;

/// The results of a scene's preparation searches, by index into its map ([module docs](self)). Serialised as two
/// byte strings ([`Wire`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PreparedParts {
    /// [`PreparedScene::route`].
    pub route: Vec<usize>,
    /// [`PreparedScene::route_lanes`].
    pub route_lanes: Vec<LaneRef>,
    /// The drivable map's entries, in order.
    pub drivable: Vec<DrivableSource>,
    /// [`PreparedScene::starting_lane`].
    pub starting_lane: Option<LaneRef>,
    /// The discrete centerline's poses `[x, y, heading]` (none without a starting lane).
    pub centerline: Option<Vec<[f64; 3]>>,
}

/// The stored form of [`PreparedParts`]: the indices as one byte string of little-endian `u32` words — the route
/// (its length, then each index), the route lanes (length, then roadblock and lane of each), the drivable-map
/// entries (length, then a tag — 0 roadblock, 1 lane, 2 intersection, 3 car park — and two indices, the second 0
/// but for lanes), the starting lane (0, 0, 0 for none, else 1, roadblock, lane) — and the centerline's poses as
/// one of little-endian `f64` triples. A field per item would cost about a hundred instructions each to decode.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Wire {
    #[serde(with = "crate::binary_frames::bytes")]
    indices: Vec<u8>,
    has_centerline: bool,
    #[serde(with = "crate::binary_frames::bytes")]
    centerline: Vec<u8>,
}

impl Serialize for PreparedParts {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut words: Vec<usize> = Vec::new();
        words.push(self.route.len());
        words.extend(&self.route);
        words.push(self.route_lanes.len());
        words.extend(self.route_lanes.iter().flat_map(|l| [l.roadblock, l.lane]));
        words.push(self.drivable.len());
        for d in &self.drivable {
            words.extend(match *d {
                DrivableSource::Roadblock(i) => [0, i, 0],
                DrivableSource::Lane(l) => [1, l.roadblock, l.lane],
                DrivableSource::Intersection(i) => [2, i, 0],
                DrivableSource::Carpark(i) => [3, i, 0],
            });
        }
        words.extend(match self.starting_lane {
            None => [0, 0, 0],
            Some(l) => [1, l.roadblock, l.lane],
        });
        let mut indices = Vec::with_capacity(4 * words.len());
        for w in words {
            let w = u32::try_from(w).map_err(|_| serde::ser::Error::custom("prepared-scene index past u32"))?;
            indices.extend_from_slice(&w.to_le_bytes());
        }
        let poses = self.centerline.as_deref().unwrap_or(&[]);
        let mut centerline = Vec::with_capacity(24 * poses.len());
        for v in poses.iter().flatten() {
            centerline.extend_from_slice(&v.to_le_bytes());
        }
        Wire { indices, has_centerline: self.centerline.is_some(), centerline }.serialize(s)
    }
}

impl<'de> Deserialize<'de> for PreparedParts {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<PreparedParts, D::Error> {
        use serde::de::Error;
        let wire = Wire::deserialize(d)?;
        if wire.indices.len() % 4 != 0 || wire.centerline.len() % 24 != 0 {
            return Err(D::Error::custom("prepared-scene byte strings of a ragged length"));
        }
        let mut words = wire.indices.chunks_exact(4).map(|c| crate::binary_frames::u32_le(c) as usize);
        let mut next = || words.next().ok_or_else(|| D::Error::custom("prepared-scene indices cut short"));
        // Lengths are read before their items; each item takes at least one word, so capacity is bounded by the
        // bytes actually present.
        let cap = |n: usize| n.min(wire.indices.len() / 4);
        let n = next()?;
        let mut route = Vec::with_capacity(cap(n));
        for _ in 0..n {
            route.push(next()?);
        }
        let n = next()?;
        let mut route_lanes = Vec::with_capacity(cap(n));
        for _ in 0..n {
            route_lanes.push(LaneRef { roadblock: next()?, lane: next()? });
        }
        let n = next()?;
        let mut drivable = Vec::with_capacity(cap(n));
        for _ in 0..n {
            let (tag, a, b) = (next()?, next()?, next()?);
            drivable.push(match (tag, b) {
                (0, 0) => DrivableSource::Roadblock(a),
                (1, _) => DrivableSource::Lane(LaneRef { roadblock: a, lane: b }),
                (2, 0) => DrivableSource::Intersection(a),
                (3, 0) => DrivableSource::Carpark(a),
                _ => return Err(D::Error::custom(format!("prepared-scene drivable entry ({tag}, {a}, {b})"))),
            });
        }
        let starting_lane = match (next()?, next()?, next()?) {
            (0, 0, 0) => None,
            (1, roadblock, lane) => Some(LaneRef { roadblock, lane }),
            t => return Err(D::Error::custom(format!("prepared-scene starting lane {t:?}"))),
        };
        if next().is_ok() {
            return Err(D::Error::custom("prepared-scene indices run on past their end"));
        }
        let f = |c: &[u8], i: usize| crate::binary_points::f64_at(c, i);
        let poses: Vec<[f64; 3]> = wire.centerline.chunks_exact(24).map(|c| [f(c, 0), f(c, 1), f(c, 2)]).collect();
        if !wire.has_centerline && !poses.is_empty() {
            return Err(D::Error::custom("prepared-scene centerline poses without a centerline"));
        }
        let centerline = wire.has_centerline.then_some(poses);
        Ok(PreparedParts { route, route_lanes, drivable, starting_lane, centerline })
    }
}

/// Why stored parts do not fit their scene.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("prepared scene: {0}")]
pub struct PartsError(String);

impl PreparedParts {
    /// Whether these parts fit `map`: every index names an object of it, and the centerline has at least two
    /// poses of finite numbers within the scene format's bounds ([`crate::format::MAX_ABS_VALUE`]; headings within
    /// ±π, as `atan2` gives them).
    pub fn check(&self, map: &Map) -> Result<(), PartsError> {
        let err = |m: String| Err(PartsError(m));
        if let Some(&i) = self.route.iter().find(|&&i| i >= map.roadblocks.len()) {
            return err(format!("route index {i} past the map's {} roadblocks", map.roadblocks.len()));
        }
        if let Some(l) = self.route_lanes.iter().chain(&self.starting_lane).find(|l| map.get_lane(**l).is_none()) {
            return err(format!("lane {l:?} is not in the map"));
        }
        if let Some(s) = self.drivable.iter().find(|s| !s.is_in(map)) {
            return err(format!("drivable-map entry {s:?} is not in the map"));
        }
        // Each appears once in what `prepare` finds (the route is deduplicated, its lanes come from a dict, the
        // drivable map takes each object once), which also bounds the rebuilt map by the map itself: a repeated
        // entry would clone a polygon once per repeat.
        if let Some(i) = first_repeat(&self.route) {
            return err(format!("route index {} repeated", self.route[i]));
        }
        if let Some(i) = first_repeat(&self.route_lanes) {
            return err(format!("route lane {:?} repeated", self.route_lanes[i]));
        }
        if let Some(i) = first_repeat(&self.drivable) {
            return err(format!("drivable-map entry {:?} repeated", self.drivable[i]));
        }
        if let Some(poses) = &self.centerline {
            if poses.len() < 2 {
                return err(format!("centerline of {} poses", poses.len()));
            }
            let bounded = |v: f64| v.is_finite() && v.abs() <= crate::format::MAX_ABS_VALUE;
            let pi = std::f64::consts::PI;
            if let Some(k) = poses.iter().position(|p| !(bounded(p[0]) && bounded(p[1]) && p[2].abs() <= pi)) {
                return err(format!("centerline pose {k} out of bounds"));
            }
        }
        Ok(())
    }

    /// The prepared scene of `scenario` these parts describe ([module docs](self)), after [`PreparedParts::check`].
    pub fn rebuild(&self, scenario: &Scenario) -> Result<PreparedScene, PartsError> {
        let map = &scenario.map;
        self.check(map)?;
        let drivable_map = DrivableMap::of_sources(map, &self.drivable)
            .ok_or_else(|| PartsError("drivable-map entry not in the map".into()))?;
        Ok(PreparedScene {
            route: self.route.clone(),
            route_lanes: self.route_lanes.clone(),
            on_route: crate::prepare::on_route(&drivable_map, &self.route_lanes),
            drivable_map,
            starting_lane: self.starting_lane,
            centerline: self
                .centerline
                .as_ref()
                .map(|poses| centerline_of(poses.iter().map(|p| Pose2::new(p[0], p[1], p[2])).collect())),
            observation: Observation::build(&scenario.agents),
        })
    }
}

/// The index of the first item that appeared before it, if any.
fn first_repeat<T: std::hash::Hash + Eq>(items: &[T]) -> Option<usize> {
    let mut seen = foldhash::HashSet::with_capacity_and_hasher(items.len(), Default::default());
    items.iter().position(|x| !seen.insert(x))
}

/// The centerline of these discrete poses (its polyline made of their points).
pub(crate) fn centerline_of(discrete: Vec<Pose2>) -> Centerline {
    let line = Polyline::new(discrete.iter().map(|p| Point::new(p.x, p.y)).collect());
    Centerline { discrete, line }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prepare::{prepare, prepare_with_parts};

    fn scene() -> Scenario {
        crate::format::load_scenario(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/scenes/highway_cut_in.json"
        )))
        .unwrap()
    }

    #[test]
    fn rebuilt_parts_give_the_prepared_scene() {
        let s = scene();
        let (prepared, parts) = prepare_with_parts(&s).unwrap();
        assert!(parts.centerline.is_some() && !parts.drivable.is_empty() && !parts.route.is_empty());
        let direct = format!("{:?}", prepare(&s).unwrap());
        assert_eq!(format!("{prepared:?}"), direct);
        assert_eq!(format!("{:?}", parts.rebuild(&s).unwrap()), direct);
        // Through the entry's binary form too.
        let back: PreparedParts = rmp_serde::from_slice(&rmp_serde::to_vec_named(&parts).unwrap()).unwrap();
        assert_eq!(back, parts);
    }

    /// The stored form refuses what it cannot read (ragged, cut short, running on, unknown tags, huge lengths)
    /// with an error, never a panic or a huge allocation.
    #[test]
    fn the_stored_form_refuses_what_it_cannot_read() {
        let s = scene();
        let (_, parts) = prepare_with_parts(&s).unwrap();
        let wire = |indices: Vec<u8>, has: bool, centerline: Vec<u8>| {
            rmp_serde::to_vec_named(&Wire { indices, has_centerline: has, centerline }).unwrap()
        };
        let words = |w: &[u32]| w.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let good: Wire = rmp_serde::from_slice(&rmp_serde::to_vec_named(&parts).unwrap()).unwrap();
        let bad = [
            wire(good.indices[..good.indices.len() - 1].to_vec(), true, good.centerline.clone()),
            wire(good.indices[..good.indices.len() - 4].to_vec(), true, good.centerline.clone()),
            wire([good.indices.clone(), words(&[0])].concat(), true, good.centerline.clone()),
            wire(good.indices.clone(), true, good.centerline[..good.centerline.len() - 8].to_vec()),
            wire(good.indices.clone(), false, good.centerline.clone()),
            wire(words(&[u32::MAX]), false, Vec::new()),
            wire(words(&[0, 0, 1, 4, 0, 0, 0, 0, 0]), false, Vec::new()),
            wire(words(&[0, 0, 1, 0, 3, 5, 0, 0, 0]), false, Vec::new()),
            wire(words(&[0, 0, 0, 2, 0, 0]), false, Vec::new()),
        ];
        for (k, b) in bad.iter().enumerate() {
            assert!(rmp_serde::from_slice::<PreparedParts>(b).is_err(), "case {k}");
        }
        let empty = wire(words(&[0, 0, 0, 0, 0, 0]), false, Vec::new());
        let p: PreparedParts = rmp_serde::from_slice(&empty).unwrap();
        assert!(p.route.is_empty() && p.drivable.is_empty() && p.starting_lane.is_none() && p.centerline.is_none());
    }

    #[test]
    fn parts_that_do_not_fit_the_map_are_refused() {
        let s = scene();
        let (_, parts) = prepare_with_parts(&s).unwrap();
        let blocks = s.map.roadblocks.len();
        let connector = (0..blocks).find(|&i| s.map.roadblocks[i].connector);
        let mut edits: Vec<Box<dyn Fn(&mut PreparedParts)>> = vec![
            Box::new(move |p| p.route.push(blocks)),
            Box::new(move |p| p.route_lanes.push(LaneRef { roadblock: blocks, lane: 0 })),
            Box::new(|p| p.route_lanes.push(LaneRef { roadblock: 0, lane: usize::MAX })),
            Box::new(move |p| p.starting_lane = Some(LaneRef { roadblock: blocks + 7, lane: 0 })),
            Box::new(move |p| p.drivable.push(DrivableSource::Roadblock(blocks))),
            Box::new(|p| p.drivable.push(DrivableSource::Intersection(usize::MAX))),
            Box::new(|p| p.drivable.push(DrivableSource::Carpark(1 << 40))),
            Box::new(|p| p.centerline.as_mut().unwrap().truncate(1)),
            Box::new(|p| p.centerline.as_mut().unwrap()[0][0] = f64::NAN),
            Box::new(|p| p.centerline.as_mut().unwrap()[1][1] = 1e300),
            Box::new(|p| p.centerline.as_mut().unwrap()[1][2] = 4.0),
            Box::new(|p| p.route.push(p.route[0])),
            Box::new(|p| p.route_lanes.push(p.route_lanes[0])),
            Box::new(|p| p.drivable.push(p.drivable[0])),
        ];
        if let Some(c) = connector {
            edits.push(Box::new(move |p| p.drivable.push(DrivableSource::Roadblock(c))));
        }
        for (k, edit) in edits.iter().enumerate() {
            let mut bad = parts.clone();
            edit(&mut bad);
            assert!(bad.check(&s.map).is_err(), "edit {k}");
            assert!(bad.rebuild(&s).is_err(), "edit {k}");
        }
        // Any in-range values are a scene, not a panic: no lanes, no centerline, every object in the drivable map.
        let mut odd = parts.clone();
        odd.route_lanes.clear();
        odd.starting_lane = None;
        odd.centerline = None;
        odd.drivable = (0..blocks).filter(|&i| !s.map.roadblocks[i].connector).map(DrivableSource::Roadblock).collect();
        assert!(odd.rebuild(&s).is_ok());
    }
}
