//! CommonRoad 2020a XML scenarios → NAVSIM-shaped scenes (`s2sim convert commonroad`).
//!
//! The recorded ego vehicle is not in these files, so every recorded car with at least `min_track_s` of track is
//! promoted to the ego of its own scenes; its recorded future is the candidate `expert`. The recipe follows the
//! golden corpus (`../shared/golden/README.md`, "Real data: CommonRoad"):
//!
//! * **map**: each lanelet is a lane (polygon = left bound + reversed right bound, centerline = mean of the two
//!   bounds resampled to equal point counts ~2 m apart); lanelets joined by same-direction `adjacentLeft/Right` are
//!   grouped into one roadblock whose polygon is the outline of the group (leftmost left bound + reversed rightmost
//!   right bound), or the convex hull of its lanes when that outline does not hold every lane vertex; lanelets
//!   named as `successorsLeft/Right/Straight` of an `<intersection>` are lane connectors in roadblock connectors,
//!   and their connected groups give the intersection polygons ([`crate::realmap`]); speed limits from `R2-1`
//!   traffic signs (m/s), else null;
//! * **ego**: the Pacifica footprint centred on the recorded box (rear axle = centre − 1.461 m along the
//!   orientation); vx = recorded speed, vy = 0, ax = recorded acceleration, ay = speed × yaw rate (orientation
//!   change over ±0.1 s); a window starts at a step with ≥ 1.5 s of history and ≥ 4 s of future, then every
//!   `stride_s`;
//! * **agents**: every other obstacle at 2 Hz (or 10 Hz), velocity = speed × (cos θ, sin θ), height 1.5 m;
//! * **route** and **driving command** as for AV2: lanes the recorded ego drives through, extended ≥ 100 m;
//! * **data-quality filter** (as NAVSIM / OpenScene filter their scenes): a window is written only when the
//!   recorded ego's footprint stays on the map's drivable area over the window's current frame and 4 s of future
//!   ([`recorded_footprint_off_map`], the same test as the scorer's DAC); `keep_off_map_egos` turns it off.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use quick_xml::events::Event;
use sim::format::{
    RawAgents, RawEgo, RawFrame, RawMap, RawReference, RawScenario, RawSource, RawTimedFrame, NATIVE_SCHEMA,
};
use sim::scenario::{AgentBox, AgentKind};
use sim::VehicleParameters;

use crate::realmap::{
    centerline, convex_hull, expert_candidates, finish_scene_parsed, intersection_areas, polygon_of, raw_roadblocks,
    relative_pose, simple_ring, wrap, ConvertError, ConvertedLog, ConvertedScene, DroppedWindow, LaneGraph, MapLane, P,
};

/// Conversion settings.
#[derive(Clone, Debug)]
pub struct CommonRoadOptions {
    /// A recorded car needs at least this much track (s) to be promoted to ego (≥ 5.5 = 1.5 s history + 4 s).
    pub min_track_s: f64,
    /// Seconds between window starts of one promoted ego.
    pub stride_s: f64,
    /// Agents at 10 Hz (51 frames, the recording itself) instead of 2 Hz (11 frames, interpolated by the scorer).
    pub agents_10hz: bool,
    /// The promoted ego's footprint.
    pub ego_footprint: EgoFootprint,
    /// Write windows whose recorded ego footprint leaves the drivable area too (the data-quality filter off).
    pub keep_off_map_egos: bool,
}

/// Which footprint a promoted CommonRoad ego gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EgoFootprint {
    /// The recorded car's own length and width (the Pacifica's proportions for axle positions; `vehicle_scope:
    /// all`), so the expert is exactly the recorded box: the default.
    #[default]
    Recorded,
    /// NAVSIM's Pacifica centred on the recorded box (the golden corpus's recipe).
    Pacifica,
}

impl Default for CommonRoadOptions {
    fn default() -> Self {
        CommonRoadOptions {
            min_track_s: 5.5,
            stride_s: 1.0,
            agents_10hz: true,
            ego_footprint: EgoFootprint::Recorded,
            keep_off_map_egos: false,
        }
    }
}

/// The ego vehicle for a recorded box `length` × `width`: the Pacifica scaled to the length (front/rear overhang,
/// wheel base and centre of gravity in proportion), with the recorded width and height 1.5 m.
pub fn recorded_vehicle(length: f64, width: f64) -> VehicleParameters {
    let p = VehicleParameters::PACIFICA;
    let k = length / p.length();
    VehicleParameters {
        width,
        front_length: p.front_length * k,
        rear_length: p.rear_length * k,
        wheel_base: p.wheel_base * k,
        cog_position_from_rear_axle: p.cog_position_from_rear_axle * k,
        height: 1.5,
    }
}

// ---------------------------------------------------------------------------------------------------------------
// A tiny DOM over quick-xml
// ---------------------------------------------------------------------------------------------------------------

/// An XML element: name, attributes, children and text.
#[derive(Clone, Debug, Default)]
pub struct Node {
    pub name: String,
    pub attrs: Vec<(String, String)>,
    pub children: Vec<Node>,
    pub text: String,
}

impl Node {
    pub fn attr(&self, k: &str) -> Option<&str> {
        self.attrs.iter().find(|(a, _)| a == k).map(|(_, v)| v.as_str())
    }
    pub fn child(&self, name: &str) -> Option<&Node> {
        self.children.iter().find(|c| c.name == name)
    }
    pub fn all<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Node> + 'a {
        self.children.iter().filter(move |c| c.name == name)
    }
    fn path(&self, names: &[&str]) -> Option<&Node> {
        let mut n = self;
        for s in names {
            n = n.child(s)?;
        }
        Some(n)
    }
}

/// Parses an XML document into its root element (the error says where; `read_scenario` adds the file).
fn parse_xml(text: &str) -> Result<Node, String> {
    let mut reader = quick_xml::Reader::from_str(text);
    reader.config_mut().trim_text(true);
    let mut stack: Vec<Node> = vec![Node::default()];
    let err = |reader: &quick_xml::Reader<&[u8]>, m: String| {
        format!("malformed XML at byte {}: {m}", reader.buffer_position())
    };
    let start = |e: &quick_xml::events::BytesStart| -> Result<Node, String> {
        let name = String::from_utf8_lossy(e.local_name().as_ref()).into_owned();
        let mut attrs = Vec::new();
        for a in e.attributes() {
            let a = a.map_err(|e| e.to_string())?;
            let v = a.normalized_value(quick_xml::XmlVersion::Implicit1_0).map_err(|e| e.to_string())?.into_owned();
            attrs.push((String::from_utf8_lossy(a.key.local_name().as_ref()).into_owned(), v));
        }
        Ok(Node { name, attrs, ..Default::default() })
    };
    loop {
        match reader.read_event() {
            Err(e) => return Err(err(&reader, e.to_string())),
            Ok(Event::Start(e)) => {
                let n = start(&e).map_err(|m| err(&reader, m))?;
                stack.push(n);
            }
            Ok(Event::Empty(e)) => {
                let n = start(&e).map_err(|m| err(&reader, m))?;
                stack.last_mut().unwrap().children.push(n);
            }
            Ok(Event::End(_)) => {
                let n = stack.pop().unwrap();
                match stack.last_mut() {
                    Some(p) => p.children.push(n),
                    _ => return Err(err(&reader, "unbalanced end tag".into())),
                }
            }
            Ok(Event::Text(t)) => {
                let s = t.decode().map_err(|e| err(&reader, e.to_string()))?;
                stack.last_mut().unwrap().text.push_str(&s);
            }
            Ok(Event::Eof) => break,
            Ok(_) => {}
        }
    }
    if stack.len() != 1 {
        return Err(format!("malformed XML: unexpected end of file inside <{}>", stack.last().unwrap().name));
    }
    let mut doc = stack.pop().unwrap();
    match doc.children.len() {
        0 => Err("malformed XML: no root element".into()),
        _ => Ok(doc.children.swap_remove(0)),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// The CommonRoad model
// ---------------------------------------------------------------------------------------------------------------

#[derive(Clone, Debug)]
struct Lanelet {
    id: String,
    left: Vec<P>,
    right: Vec<P>,
    successors: Vec<String>,
    adj_left_same: Option<String>,
    adj_right_same: Option<String>,
    signs: Vec<String>,
}

#[derive(Clone, Copy, Debug)]
struct State {
    step: i64,
    x: f64,
    y: f64,
    theta: f64,
    v: f64,
    a: f64,
}

#[derive(Clone, Debug)]
struct Obstacle {
    id: String,
    kind: AgentKind,
    length: f64,
    width: f64,
    /// Sorted by step, one per step.
    states: Vec<State>,
}

impl Obstacle {
    fn at(&self, step: i64) -> Option<&State> {
        self.states.binary_search_by_key(&step, |s| s.step).ok().map(|i| &self.states[i])
    }
}

fn num(n: &Node, what: &str) -> Result<f64, String> {
    let v: f64 = n.text.trim().parse().map_err(|_| format!("{what}: `{}` is not a number", n.text.trim()))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{what}: not finite"))
    }
}

fn exact(n: &Node, field: &str, what: &str) -> Result<f64, String> {
    let f = n.child(field).ok_or_else(|| format!("{what}: missing <{field}>"))?;
    match f.child("exact") {
        Some(e) => num(e, &format!("{what}.{field}")),
        None => match (f.child("intervalStart"), f.child("intervalEnd")) {
            (Some(a), Some(b)) => Ok((num(a, what)? + num(b, what)?) / 2.0),
            _ => Err(format!("{what}: <{field}> has no <exact> value")),
        },
    }
}

fn points(n: Option<&Node>, what: &str) -> Result<Vec<P>, String> {
    let n = n.ok_or_else(|| format!("{what}: missing"))?;
    n.all("point")
        .enumerate()
        .map(|(i, p)| {
            let x = p.child("x").ok_or_else(|| format!("{what}.point[{i}]: missing <x>"))?;
            let y = p.child("y").ok_or_else(|| format!("{what}.point[{i}]: missing <y>"))?;
            Ok([num(x, what)?, num(y, what)?])
        })
        .collect()
}

fn state_of(n: &Node, what: &str) -> Result<State, String> {
    let pos = n.path(&["position", "point"]).ok_or_else(|| format!("{what}: missing <position><point>"))?;
    let x = num(pos.child("x").ok_or_else(|| format!("{what}: missing x"))?, what)?;
    let y = num(pos.child("y").ok_or_else(|| format!("{what}: missing y"))?, what)?;
    Ok(State {
        step: exact(n, "time", what)?.round() as i64,
        x,
        y,
        theta: exact(n, "orientation", what)?,
        v: exact(n, "velocity", what).unwrap_or(0.0),
        a: exact(n, "acceleration", what).unwrap_or(0.0),
    })
}

fn obstacle_kind(t: &str) -> AgentKind {
    match t {
        "car" | "truck" | "bus" | "priorityVehicle" | "taxi" | "parkedVehicle" => AgentKind::Vehicle,
        "bicycle" | "motorcycle" => AgentKind::Bicycle,
        "pedestrian" => AgentKind::Pedestrian,
        "constructionZone" | "roadBoundary" | "building" | "pillar" | "median_strip" => AgentKind::Barrier,
        _ => AgentKind::GenericObject,
    }
}

struct Scenario {
    benchmark: String,
    dt: f64,
    lanelets: Vec<Lanelet>,
    connectors: HashSet<String>,
    speed_signs: HashMap<String, f64>,
    obstacles: Vec<Obstacle>,
}

fn read_scenario(path: &Path) -> Result<Scenario, ConvertError> {
    let e = |m: String| ConvertError::new(path, m);
    let bytes = sim::limits::read_file(path).map_err(|r| e(r.to_string()))?;
    let text = String::from_utf8(bytes).map_err(|_| e("not UTF-8 text".into()))?;
    let root = parse_xml(&text).map_err(e)?;
    if root.name != "commonRoad" {
        return Err(e(format!("root element is <{}>, expected <commonRoad>", root.name)));
    }
    let benchmark = root
        .attr("benchmarkID")
        .map(str::to_string)
        .unwrap_or_else(|| path.file_stem().unwrap_or_default().to_string_lossy().into_owned());
    let dt: f64 = match root.attr("timeStepSize") {
        None => 0.1,
        Some(s) => {
            s.trim().parse().map_err(|_| e(format!("timeStepSize `{}` is not a number", sim::limits::clip(s))))?
        }
    };
    // Written so that NaN fails too.
    if !((dt - 0.1).abs() <= 1e-9) {
        return Err(e(format!("timeStepSize {dt}: only 0.1 s recordings are supported")));
    }
    let mut lanelets = Vec::new();
    for l in root.all("lanelet") {
        let id = l.attr("id").ok_or_else(|| e("a <lanelet> has no id".into()))?.to_string();
        let what = format!("lanelet {id}");
        let adj = |name: &str| {
            l.child(name)
                .filter(|a| a.attr("drivingDir") == Some("same"))
                .and_then(|a| a.attr("ref"))
                .map(str::to_string)
        };
        lanelets.push(Lanelet {
            left: points(l.child("leftBound"), &format!("{what}.leftBound")).map_err(e)?,
            right: points(l.child("rightBound"), &format!("{what}.rightBound")).map_err(e)?,
            successors: l.all("successor").filter_map(|s| s.attr("ref")).map(str::to_string).collect(),
            adj_left_same: adj("adjacentLeft"),
            adj_right_same: adj("adjacentRight"),
            signs: l.all("trafficSignRef").filter_map(|s| s.attr("ref")).map(str::to_string).collect(),
            id,
        });
    }
    if lanelets.is_empty() {
        return Err(e("no <lanelet> elements (no road network)".into()));
    }
    let mut speed_signs = HashMap::new();
    for s in root.all("trafficSign") {
        let Some(id) = s.attr("id") else { continue };
        for el in s.all("trafficSignElement") {
            let code = el.child("trafficSignID").map(|c| c.text.trim()).unwrap_or("");
            if code == "R2-1" {
                if let Some(v) = el.child("additionalValue").and_then(|v| v.text.trim().parse::<f64>().ok()) {
                    if v.is_finite() && v > 0.0 {
                        speed_signs.insert(id.to_string(), v);
                    }
                }
            }
        }
    }
    let mut connectors = HashSet::new();
    for i in root.all("intersection") {
        for inc in i.all("incoming") {
            for tag in ["successorsLeft", "successorsRight", "successorsStraight"] {
                for s in inc.all(tag) {
                    if let Some(r) = s.attr("ref") {
                        connectors.insert(r.to_string());
                    }
                }
            }
        }
    }
    let mut obstacles = Vec::new();
    for o in root.all("dynamicObstacle") {
        let id = o.attr("id").ok_or_else(|| e("a <dynamicObstacle> has no id".into()))?.to_string();
        let what = format!("dynamicObstacle {id}");
        let kind = obstacle_kind(o.child("type").map(|t| t.text.trim()).unwrap_or(""));
        let Some(rect) = o.path(&["shape", "rectangle"]) else {
            return Err(e(format!("{what}: only <rectangle> shapes are supported")));
        };
        let length = num(rect.child("length").ok_or_else(|| e(format!("{what}: rectangle without length")))?, &what)
            .map_err(e)?;
        let width =
            num(rect.child("width").ok_or_else(|| e(format!("{what}: rectangle without width")))?, &what).map_err(e)?;
        if !(length > 0.0 && width > 0.0) {
            return Err(e(format!("{what}: rectangle {length} x {width} m must have positive size")));
        }
        let mut states =
            vec![state_of(o.child("initialState").ok_or_else(|| e(format!("{what}: missing <initialState>")))?, &what)
                .map_err(e)?];
        if let Some(tr) = o.child("trajectory") {
            for (k, s) in tr.all("state").enumerate() {
                states.push(state_of(s, &format!("{what}.trajectory.state[{k}]")).map_err(e)?);
            }
        }
        states.sort_by_key(|s| s.step);
        states.dedup_by_key(|s| s.step);
        obstacles.push(Obstacle { id, kind, length, width, states });
    }
    if obstacles.is_empty() {
        return Err(e("no <dynamicObstacle> elements (empty recording)".into()));
    }
    Ok(Scenario { benchmark, dt, lanelets, connectors, speed_signs, obstacles })
}

// ---------------------------------------------------------------------------------------------------------------
// Map
// ---------------------------------------------------------------------------------------------------------------

struct CrMap {
    graph: LaneGraph,
    roadblocks: Vec<sim::format::RawRoadblock>,
    intersections: Vec<sim::format::RawArea>,
    warnings: Vec<String>,
}

fn build_map(sc: &Scenario, path: &Path) -> Result<CrMap, ConvertError> {
    let mut warnings = Vec::new();
    let by_id: HashMap<&str, usize> = sc.lanelets.iter().enumerate().map(|(i, l)| (l.id.as_str(), i)).collect();
    let is_conn = |i: usize| sc.connectors.contains(&sc.lanelets[i].id);
    // Union-find over same-direction neighbours of the same kind (lane / connector).
    let n = sc.lanelets.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        p[i] = r;
        r
    }
    for (i, l) in sc.lanelets.iter().enumerate() {
        for adj in [&l.adj_left_same, &l.adj_right_same].into_iter().flatten() {
            if let Some(&j) = by_id.get(adj.as_str()) {
                if is_conn(i) == is_conn(j) {
                    let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                    if a != b {
                        parent[a.max(b)] = a.min(b);
                    }
                }
            }
        }
    }
    let mut lanes = Vec::new();
    let mut members: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    let mut lane_of: HashMap<usize, usize> = HashMap::new();
    for (i, l) in sc.lanelets.iter().enumerate() {
        if l.left.len() < 2 || l.right.len() < 2 {
            warnings.push(format!("{}: lanelet {}: bound with < 2 points, skipped", path.display(), l.id));
            continue;
        }
        let ring: Vec<P> = l.left.iter().chain(l.right.iter().rev()).copied().collect();
        let Some((polygon, hull)) = simple_ring(&ring) else {
            warnings.push(format!("{}: lanelet {}: degenerate polygon, skipped", path.display(), l.id));
            continue;
        };
        if hull {
            warnings.push(format!(
                "{}: lanelet {}: ring not simple, replaced by its convex hull",
                path.display(),
                l.id
            ));
        }
        let root = find(&mut parent, i);
        members.entry(root).or_default().push(i);
        let speed = l.signs.iter().filter_map(|s| sc.speed_signs.get(s)).copied().reduce(f64::min);
        lane_of.insert(i, lanes.len());
        lanes.push(MapLane {
            id: format!("ll{}", l.id),
            roadblock: format!("rb{}", sc.lanelets[root].id),
            connector: is_conn(i),
            polygon,
            centerline: centerline(&l.left, &l.right, 2.0),
            successors: l.successors.iter().map(|s| format!("ll{s}")).collect(),
            speed_limit_mps: speed,
        });
    }
    // Roadblock polygons: outline of the group from left to right, or the hull of its lanes.
    let mut rb_polygons: BTreeMap<String, Vec<P>> = BTreeMap::new();
    for (root, ms) in &members {
        let rb = format!("rb{}", sc.lanelets[*root].id);
        if ms.len() == 1 {
            continue;
        }
        let in_group: HashSet<&str> = ms.iter().map(|&i| sc.lanelets[i].id.as_str()).collect();
        let leftmost =
            ms.iter().copied().find(|&i| sc.lanelets[i].adj_left_same.as_deref().is_none_or(|a| !in_group.contains(a)));
        let rightmost = ms
            .iter()
            .copied()
            .find(|&i| sc.lanelets[i].adj_right_same.as_deref().is_none_or(|a| !in_group.contains(a)));
        let mut chosen: Option<Vec<P>> = None;
        if let (Some(lm), Some(rm)) = (leftmost, rightmost) {
            let ring: Vec<P> = sc.lanelets[lm].left.iter().chain(sc.lanelets[rm].right.iter().rev()).copied().collect();
            if let Some((r, false)) = simple_ring(&ring) {
                let poly = polygon_of(&r);
                let covers = ms.iter().filter_map(|i| lane_of.get(i)).all(|&li| {
                    lanes[li].polygon.iter().all(|p| {
                        let pt = sim::Point::new(p[0], p[1]);
                        poly.covers_point(&pt) || poly.distance_to_point(&pt) < 1e-6
                    })
                });
                if covers {
                    chosen = Some(r);
                }
            }
        }
        let ring = chosen.unwrap_or_else(|| {
            let pts: Vec<P> =
                ms.iter().filter_map(|i| lane_of.get(i)).flat_map(|&li| lanes[li].polygon.clone()).collect();
            convex_hull(&pts)
        });
        rb_polygons.insert(rb, ring);
    }
    // Order lanes by roadblock (first appearance) so each roadblock's lanes are contiguous.
    let mut order: Vec<String> = Vec::new();
    for l in &lanes {
        if !order.contains(&l.roadblock) {
            order.push(l.roadblock.clone());
        }
    }
    let rank: HashMap<&str, usize> = order.iter().enumerate().map(|(i, r)| (r.as_str(), i)).collect();
    let mut sorted = lanes.clone();
    sorted.sort_by_key(|l| rank[l.roadblock.as_str()]);
    let keep: HashSet<String> = sorted.iter().map(|l| l.id.clone()).collect();
    let roadblocks = raw_roadblocks(&sorted, &rb_polygons, &keep);
    let connector_rings: Vec<Vec<P>> = sorted.iter().filter(|l| l.connector).map(|l| l.polygon.clone()).collect();
    let intersections = intersection_areas(&connector_rings);
    Ok(CrMap { graph: LaneGraph::new(sorted), roadblocks, intersections, warnings })
}

// ---------------------------------------------------------------------------------------------------------------
// Scenes
// ---------------------------------------------------------------------------------------------------------------

/// Converts one CommonRoad file into scenes: per promoted ego (document order), windows in time order.
pub fn convert_file(path: &Path, opts: &CommonRoadOptions) -> Result<ConvertedLog, ConvertError> {
    if !path.is_file() {
        return Err(ConvertError::new(path, "no such file"));
    }
    if !(opts.stride_s > 0.0 && opts.stride_s.is_finite()) {
        return Err(ConvertError::new(path, format!("stride must be > 0 s, got {}", opts.stride_s)));
    }
    if !(opts.min_track_s >= 5.5) {
        return Err(ConvertError::new(
            path,
            format!("--min-track-s must be ≥ 5.5 (1.5 s history + 4 s future), got {}", opts.min_track_s),
        ));
    }
    let sc = read_scenario(path)?;
    let map = build_map(&sc, path)?;
    let mut warnings = map.warnings.clone();
    let steps_per_s = (1.0 / sc.dt).round() as i64;
    let hist = (1.5 * steps_per_s as f64).round() as i64;
    let fut = 4 * steps_per_s;
    let min_steps = (opts.min_track_s * steps_per_s as f64 - 1e-6).ceil() as i64;
    let stride = ((opts.stride_s * steps_per_s as f64).round() as i64).max(1);
    let short = sc.benchmark.trim_start_matches("USA_").trim_start_matches("DEU_").trim_end_matches("_T-1").to_string();
    let mut scenes: Vec<ConvertedScene> = Vec::new();
    let mut dropped = Vec::new();
    let mut longest = 0.0f64;
    // The scenes are held until written: bounded, so a huge recording is an error, not an exhausted machine.
    let budget = sim::limits::max_file_bytes().saturating_mul(4);
    let mut held = 0u64;
    for ego in &sc.obstacles {
        let (first, last) = (ego.states[0].step, ego.states[ego.states.len() - 1].step);
        longest = longest.max((last - first) as f64 * sc.dt);
        if ego.kind != AgentKind::Vehicle || last - first < min_steps || ego.states.len() as i64 != last - first + 1 {
            continue;
        }
        let mut t0 = first + hist;
        while t0 + fut <= last {
            let before = scenes.len();
            match scene(path, &sc, &map, ego, t0, &short, opts) {
                Ok((s, None)) => scenes.push(s),
                Ok((s, Some(off))) if opts.keep_off_map_egos => {
                    warnings.push(format!("kept {} (--keep-off-map-egos): {off}", s.token));
                    scenes.push(s);
                }
                Ok((s, Some(off))) => dropped.push(DroppedWindow { token: s.token, reason: off.to_string() }),
                Err(e) => warnings.push(format!("skipped ego {} at step {t0}: {e}", ego.id)),
            }
            t0 += stride;
            if scenes.len() > before {
                held = held.saturating_add(scenes.last().map_or(0, |s| s.json.len() as u64));
            }
            if held > budget {
                return Err(ConvertError::new(
                    path,
                    format!(
                        "its scenes would hold more than {} MiB in memory (4 × the file size limit) after {} scenes; \
                         convert with a larger --stride-s or --min-track-s, split the file, or raise --max-file-mb",
                        budget >> 20,
                        scenes.len()
                    ),
                ));
            }
        }
    }
    if scenes.is_empty() {
        let why = if dropped.is_empty() {
            format!("no recorded car has ≥ {} s of continuous track (longest track {longest:.1} s)", opts.min_track_s)
        } else {
            format!(
                "all {} windows have the recorded ego off the lanelet map (--keep-off-map-egos keeps them)",
                dropped.len()
            )
        };
        return Err(ConvertError::new(
            path,
            format!(
                "no scene: {why}{}",
                if warnings.is_empty() { String::new() } else { format!("; {}", warnings.join("; ")) }
            ),
        ));
    }
    Ok(ConvertedLog { log_id: sc.benchmark.clone(), scenes, dropped, warnings })
}

/// Where a window's recorded ego footprint leaves the drivable area (see [`recorded_footprint_off_map`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffMap {
    /// Time after the window's current frame of the first 10 Hz state with a corner off the drivable area, s.
    pub first_off_s: f64,
    /// The largest distance of such a corner from the nearest drivable polygon over the window, m.
    pub worst_outside_m: f64,
}

impl std::fmt::Display for OffMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "recorded ego footprint leaves the lanelet map's drivable area at +{:.1} s ", self.first_off_s)?;
        if self.worst_outside_m.is_finite() {
            write!(f, "(worst corner {:.2} m outside)", self.worst_outside_m)
        } else {
            write!(f, "(no drivable polygon within 100 m)")
        }
    }
}

/// The data-quality filter for ego promotion. The recorded rear-axle poses `poses` (10 Hz, the window's current
/// frame first) with `scene`'s scoring footprint are tested exactly as the scorer's DAC tests a rollout
/// (`scorer::ego_area`): the drivable map is NAVSIM's 100 m `PDMDrivableMap` around the ego centre at the current
/// frame, and every corner must lie strictly inside a roadblock, intersection or car-park polygon. `None` when the
/// footprint stays on the drivable area at every pose. Only the recording and the map are looked at.
pub fn recorded_footprint_off_map(scene: &sim::scenario::Scenario, poses: &[[f64; 3]], dt_s: f64) -> Option<OffMap> {
    use sim::drivable_map::DrivableMap;
    use sim::geometry::{Point, Quad};
    let vehicle = scene.scoring_vehicle();
    let map = DrivableMap::build(&scene.map, &sim::prepare::ego_center(scene));
    let drivable: Vec<&sim::geometry::Polygon> =
        map.entries.iter().filter(|e| e.layer.is_drivable()).map(|e| &e.polygon).collect();
    let d = vehicle.rear_axle_to_center();
    let mut off: Option<OffMap> = None;
    for (k, p) in poses.iter().enumerate() {
        let center = Point::new(p[0] + d * p[2].cos(), p[1] + d * p[2].sin());
        let quad = Quad::from_center(&center, p[2], vehicle.length(), vehicle.width);
        for c in &quad.corners {
            if drivable.iter().any(|poly| poly.contains_point(c)) {
                continue;
            }
            let outside = drivable.iter().map(|poly| poly.distance_to_point(c)).fold(f64::INFINITY, f64::min);
            let o = off.get_or_insert(OffMap { first_off_s: k as f64 * dt_s, worst_outside_m: 0.0 });
            o.worst_outside_m = o.worst_outside_m.max(outside);
        }
    }
    off
}

fn rear_axle(s: &State, v: &VehicleParameters) -> [f64; 3] {
    let b = v.rear_axle_to_center();
    [s.x - b * s.theta.cos(), s.y - b * s.theta.sin(), s.theta]
}

fn scene(
    path: &Path,
    sc: &Scenario,
    map: &CrMap,
    ego: &Obstacle,
    t0: i64,
    short: &str,
    opts: &CommonRoadOptions,
) -> Result<(ConvertedScene, Option<OffMap>), ConvertError> {
    let st =
        |k: i64| ego.at(k).ok_or_else(|| ConvertError::new(path, format!("ego {} has no state at step {k}", ego.id)));
    let s0 = *st(t0)?;
    let vehicle = match opts.ego_footprint {
        EgoFootprint::Pacifica => VehicleParameters::PACIFICA,
        EgoFootprint::Recorded => recorded_vehicle(ego.length, ego.width),
    };
    let rear_axle = |s: &State| rear_axle(s, &vehicle);
    let p0 = rear_axle(&s0);
    let yaw_rate = {
        let (a, b) = (ego.at(t0 - 1).unwrap_or(&s0), ego.at(t0 + 1).unwrap_or(&s0));
        let dt = (b.step - a.step) as f64 * sc.dt;
        if dt > 0.0 {
            wrap(b.theta - a.theta) / dt
        } else {
            0.0
        }
    };
    let history: Vec<[f64; 3]> = [15, 10, 5, 0].iter().map(|&k| st(t0 - k).map(rear_axle)).collect::<Result<_, _>>()?;
    let expert: Vec<[f64; 3]> =
        (1..=8).map(|k| st(t0 + 5 * k).map(|s| relative_pose(&p0, &rear_axle(s)))).collect::<Result<_, _>>()?;
    let path_poses: Vec<[f64; 3]> = ego.states.iter().filter(|s| s.step >= t0).map(rear_axle).collect();
    let route = map.graph.route(&path_poses);
    if route.is_empty() {
        return Err(ConvertError::new(
            path,
            format!("ego {} at step {t0} is on no lanelet aligned with its heading", ego.id),
        ));
    }
    let command = map.graph.driving_command(&route, &p0);

    let step = if opts.agents_10hz { 1 } else { 5 };
    let mut frames = Vec::new();
    let mut seen: HashSet<&str> = HashSet::new();
    for (k, t) in (t0..=t0 + 50).step_by(step).enumerate() {
        let mut boxes = Vec::new();
        for o in &sc.obstacles {
            if o.id == ego.id {
                continue;
            }
            if let Some(s) = o.at(t) {
                seen.insert(o.id.as_str());
                let moving = o.kind.is_agent();
                boxes.push(AgentBox {
                    id: format!("cr{}", o.id).into(),
                    kind: o.kind,
                    x: s.x,
                    y: s.y,
                    heading: s.theta,
                    length: o.length,
                    width: o.width,
                    height: 1.5,
                    vx: if moving { s.v * s.theta.cos() } else { 0.0 },
                    vy: if moving { s.v * s.theta.sin() } else { 0.0 },
                });
            }
        }
        frames.push(RawFrame::Timed(RawTimedFrame { time_s: (k * step) as f64 * 0.1, boxes }));
    }
    let token = format!("cr_{short}_o{}_t{:03}", ego.id, t0);
    let mut other = serde_json::Map::new();
    other.insert("dataset".into(), "CommonRoad 2020a / NGSIM (CommonRoad, TUM)".into());
    other.insert("benchmark".into(), sc.benchmark.clone().into());
    other.insert("ego_obstacle_id".into(), ego.id.clone().into());
    other.insert("start_step".into(), t0.into());
    let raw = RawScenario {
        schema: NATIVE_SCHEMA.into(),
        name: None,
        token: Some(token.clone()),
        log_id: Some(sc.benchmark.clone()),
        category: Some("real_commonroad".into()),
        description: Some(format!(
            "CommonRoad {} (NGSIM); recorded car {} promoted to ego at step {t0} (t={:.1} s, {} footprint centred on the recorded box), {:.2} m/s; {} other obstacles at {} Hz; map: {} roadblocks from {} lanelets, {} intersection polygon(s); route of {} lanes; candidate: recorded expert future.",
            sc.benchmark, ego.id, t0 as f64 * sc.dt,
            match opts.ego_footprint { EgoFootprint::Pacifica => "Pacifica".to_string(), EgoFootprint::Recorded => format!("recorded {:.2} x {:.2} m", ego.length, ego.width) },
            s0.v, seen.len(), if opts.agents_10hz { 10 } else { 2 },
            map.roadblocks.len(), sc.lanelets.len(), map.intersections.len(), route.len()
        )),
        seed: None,
        source: Some(RawSource { ego_history_xyh_2hz: None, other }),
        ego: RawEgo { x: p0[0], y: p0[1], heading: p0[2], vx: s0.v, vy: 0.0, ax: s0.a, ay: s0.v * yaw_rate, time_us: None },
        vehicle: (opts.ego_footprint == EgoFootprint::Recorded).then_some(vehicle),
        vehicle_scope: (opts.ego_footprint == EgoFootprint::Recorded).then_some(sim::scenario::VehicleScope::All),
        ego_history_xyh_2hz: Some(history),
        map: RawMap {
            roadblocks: Some(map.roadblocks.clone()),
            intersections: Some(map.intersections.clone()),
            carparks: Some(Vec::new()),
            route_roadblock_ids: Some(map.graph.route_roadblocks(&route)),
            ..Default::default()
        },
        traffic_lights: Vec::new(),
        agents: RawAgents { dt: None, frames },
        driving_command: Some(command),
        trajectory: None,
        candidates: expert_candidates(expert),
        reference: RawReference::PdmClosed {},
        cameras: None,
    };
    let (json, parsed) = finish_scene_parsed(&raw, path)?;
    // The filter's poses: the current frame and the 4 s future at 10 Hz, what the scorer's 41 states cover.
    let window: Vec<[f64; 3]> = (t0..=t0 + 40).map(|k| st(k).map(rear_axle)).collect::<Result<_, _>>()?;
    let off = recorded_footprint_off_map(&parsed, &window, sc.dt);
    Ok((ConvertedScene { token, time_ns: (t0.max(0) as u64) * 100_000_000, json }, off))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str, xml: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("s2sim-cr-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join(name);
        std::fs::write(&p, xml).unwrap();
        p
    }

    fn lanelet(id: u32, x0: f64, succ: Option<u32>) -> String {
        let pt = |x: f64, y: f64| format!("<point><x>{x}</x><y>{y}</y></point>");
        format!(
            "<lanelet id=\"{id}\"><leftBound>{}{}</leftBound><rightBound>{}{}</rightBound>{}<trafficSignRef ref=\"900\"/></lanelet>",
            pt(x0, 1.8),
            pt(x0 + 100.0, 1.8),
            pt(x0, -1.8),
            pt(x0 + 100.0, -1.8),
            succ.map(|s| format!("<successor ref=\"{s}\"/>")).unwrap_or_default()
        )
    }

    fn state(tag: &str, t: i64, x: f64, v: f64) -> String {
        state_at(tag, t, x, 0.0, v)
    }

    fn state_at(tag: &str, t: i64, x: f64, y: f64, v: f64) -> String {
        format!(
            "<{tag}><position><point><x>{x}</x><y>{y}</y></point></position><orientation><exact>0.0</exact></orientation><time><exact>{t}</exact></time><velocity><exact>{v}</exact></velocity><acceleration><exact>0.0</exact></acceleration></{tag}>"
        )
    }

    fn obstacle(id: u32, x0: f64, v: f64, steps: i64) -> String {
        let traj: String = (1..steps).map(|t| state("state", t, x0 + v * 0.1 * t as f64, v)).collect();
        format!(
            "<dynamicObstacle id=\"{id}\"><type>car</type><shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape>{}<trajectory>{traj}</trajectory></dynamicObstacle>",
            state("initialState", 0, x0, v)
        )
    }

    /// A car at `x0` drifting sideways at `vy` m/s (heading kept at 0, as NGSIM's jittery tracks do).
    fn drifting(id: u32, x0: f64, v: f64, vy: f64, steps: i64) -> String {
        let s = |tag: &str, t: i64| state_at(tag, t, x0 + v * 0.1 * t as f64, vy * 0.1 * t as f64, v);
        let traj: String = (1..steps).map(|t| s("state", t)).collect();
        format!(
            "<dynamicObstacle id=\"{id}\"><type>car</type><shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape>{}<trajectory>{traj}</trajectory></dynamicObstacle>",
            s("initialState", 0)
        )
    }

    fn scenario(obstacles: &str) -> String {
        format!(
            "<?xml version=\"1.0\" ?><commonRoad benchmarkID=\"USA_Test-1_1_T-1\" commonRoadVersion=\"2020a\" timeStepSize=\"0.1\">{}{}{}<trafficSign id=\"900\"><trafficSignElement><trafficSignID>R2-1</trafficSignID><additionalValue>13.4112</additionalValue></trafficSignElement></trafficSign>{obstacles}</commonRoad>",
            lanelet(1, -50.0, Some(2)),
            lanelet(2, 50.0, Some(3)),
            lanelet(3, 150.0, None)
        )
    }

    #[test]
    fn each_long_track_becomes_an_ego() {
        // Car 10 (60 steps = 5.9 s) and car 11 (70 steps) are promoted; car 12 (30 steps) is not.
        let xml = scenario(&(obstacle(10, 0.0, 8.0, 60) + &obstacle(11, 30.0, 8.0, 70) + &obstacle(12, 60.0, 5.0, 30)));
        let p = tmp("ok.xml", &xml);
        let log = convert_file(&p, &CommonRoadOptions::default()).unwrap();
        let tokens: Vec<&str> = log.scenes.iter().map(|s| s.token.as_str()).collect();
        assert_eq!(
            tokens,
            ["cr_Test-1_1_o10_t015", "cr_Test-1_1_o11_t015", "cr_Test-1_1_o11_t025"],
            "{:?}",
            log.warnings
        );
        let s = sim::format::parse_scenario(&log.scenes[0].json).unwrap();
        assert_eq!(s.agents.frames.len(), 51);
        assert!(s.agents.frames[0].iter().all(|b| &*b.id != "cr10"));
        assert_eq!(s.agents.frames[0].len(), 2);
        assert!((s.ego.vx_mps - 8.0).abs() < 1e-12);
        // Recorded footprint: rear axle = centre − 1.461·(4.5 / 5.176) m.
        let k = 4.5 / VehicleParameters::PACIFICA.length();
        assert!((s.ego.rear_axle.x - (12.0 - 1.461 * k)).abs() < 1e-9, "{}", s.ego.rear_axle.x);
        assert!((s.vehicle.width - 1.8).abs() < 1e-12);
        assert_eq!(s.candidates[0].name, "expert");
        assert!((s.candidates[0].trajectory.poses[7].x - 32.0).abs() < 1e-9);
        assert_eq!(s.map.lane(s.map.lane_ref("ll1").unwrap()).speed_limit_mps, Some(13.4112));
        assert_eq!(s.map.route_roadblock_ids, vec!["rb1", "rb2"]);
        // The golden recipe: Pacifica footprint, 2 Hz agents.
        let opts =
            CommonRoadOptions { ego_footprint: EgoFootprint::Pacifica, agents_10hz: false, ..Default::default() };
        let log = convert_file(&p, &opts).unwrap();
        let s = sim::format::parse_scenario(&log.scenes[0].json).unwrap();
        assert_eq!(s.agents.frames.len(), 11);
        assert!((s.ego.rear_axle.x - (12.0 - 1.461)).abs() < 1e-9);
        assert_eq!(s.vehicle, VehicleParameters::PACIFICA);
    }

    #[test]
    fn time_step_sizes_other_than_0_1_are_refused_nan_included() {
        let xml = scenario(&obstacle(10, 0.0, 8.0, 60));
        for (bad, needle) in [("NaN", "timeStepSize NaN"), ("0.2", "timeStepSize 0.2"), ("fast", "not a number")] {
            let p =
                tmp(&format!("dt_{bad}.xml"), &xml.replace("timeStepSize=\"0.1\"", &format!("timeStepSize=\"{bad}\"")));
            let e = convert_file(&p, &CommonRoadOptions::default()).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad}: {e}");
        }
    }

    #[test]
    fn windows_with_the_recorded_ego_off_the_map_are_dropped() {
        // The map is one 3.6 m wide road (y ∈ [−1.8, 1.8]); car 10 drives along its middle. Car 13 (1.8 m wide)
        // drifts left at 0.22 m/s from y = 0: its left corners cross y = 1.8 after 4.09 s, so its only window
        // (step 15: current frame 1.5 s, future to 5.5 s) leaves the map. Car 14 drifts at 0.105 m/s and stays on
        // the road until 8.57 s: its windows at steps 15 … 45 end by 8.5 s and are kept, the one at 55 is not.
        let xml = scenario(
            &(obstacle(10, 0.0, 8.0, 60) + &drifting(13, 30.0, 8.0, 0.22, 60) + &drifting(14, -40.0, 8.0, 0.105, 100)),
        );
        let p = tmp("offmap.xml", &xml);
        let log = convert_file(&p, &CommonRoadOptions::default()).unwrap();
        let tokens: Vec<&str> = log.scenes.iter().map(|s| s.token.as_str()).collect();
        assert_eq!(
            tokens,
            [
                "cr_Test-1_1_o10_t015",
                "cr_Test-1_1_o14_t015",
                "cr_Test-1_1_o14_t025",
                "cr_Test-1_1_o14_t035",
                "cr_Test-1_1_o14_t045"
            ],
            "{:?}",
            log.dropped
        );
        let dropped: Vec<&str> = log.dropped.iter().map(|d| d.token.as_str()).collect();
        assert_eq!(dropped, ["cr_Test-1_1_o13_t015", "cr_Test-1_1_o14_t055"]);
        // Car 13's left corners are first outside at the 10 Hz state 4.1 s = +2.6 s after its current frame; by
        // 5.5 s they are 0.9 + 0.22 · 5.5 − 1.8 = 0.31 m beyond the edge.
        let r = &log.dropped[0].reason;
        assert!(r.contains("at +2.6 s") && r.contains("0.31 m outside"), "{r}");
        assert!(log.warnings.is_empty(), "{:?}", log.warnings);
        // The filter off: every window is written, and each off-map one is named in a warning.
        let keep = CommonRoadOptions { keep_off_map_egos: true, ..Default::default() };
        let all = convert_file(&p, &keep).unwrap();
        assert_eq!(all.scenes.len(), 7);
        assert!(all.dropped.is_empty());
        assert_eq!(all.warnings.len(), 2, "{:?}", all.warnings);
        assert!(all.warnings[0].starts_with("kept cr_Test-1_1_o13_t015 (--keep-off-map-egos): recorded ego footprint"));
        // Only off-map windows: a file whose every window is off the map is an error saying so.
        let p = tmp("alloff.xml", &scenario(&drifting(13, 30.0, 8.0, 0.22, 60)));
        let e = convert_file(&p, &CommonRoadOptions::default()).unwrap_err().to_string();
        assert!(
            e.contains("alloff.xml") && e.contains("all 1 windows have the recorded ego off the lanelet map"),
            "{e}"
        );
    }

    #[test]
    fn failures_name_the_file_and_the_problem() {
        let o = CommonRoadOptions::default();
        let e = convert_file(Path::new("/nonexistent/x.xml"), &o).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/x.xml") && e.contains("no such file"), "{e}");
        let p = tmp("corrupt.xml", "<commonRoad><lanelet id=\"1\"><leftBound></lanelet>");
        let e = convert_file(&p, &o).unwrap_err().to_string();
        assert!(e.contains("corrupt.xml") && e.contains("malformed XML"), "{e}");
        let p = tmp("truncated.xml", &scenario(&obstacle(10, 0.0, 8.0, 60))[..2000]);
        let e = convert_file(&p, &o).unwrap_err().to_string();
        assert!(e.contains("truncated.xml") && e.contains("malformed XML"), "{e}");
        let p = tmp("notcr.xml", "<osm></osm>");
        let e = convert_file(&p, &o).unwrap_err().to_string();
        assert!(e.contains("expected <commonRoad>"), "{e}");
        let p = tmp("empty.xml", &scenario(""));
        let e = convert_file(&p, &o).unwrap_err().to_string();
        assert!(e.contains("empty.xml") && e.contains("empty recording"), "{e}");
        let p = tmp("short.xml", &scenario(&obstacle(10, 0.0, 8.0, 40)));
        let e = convert_file(&p, &o).unwrap_err().to_string();
        assert!(e.contains("short.xml") && e.contains("longest track 3.9 s"), "{e}");
        let p = tmp(
            "nonum.xml",
            &scenario(&obstacle(10, 0.0, 8.0, 60)).replace("<length>4.5</length>", "<length>long</length>"),
        );
        let e = convert_file(&p, &o).unwrap_err().to_string();
        assert!(e.contains("dynamicObstacle 10") && e.contains("not a number"), "{e}");
        let bad = CommonRoadOptions { min_track_s: 3.0, ..Default::default() };
        assert!(convert_file(&tmp("ok2.xml", &scenario("")), &bad).unwrap_err().to_string().contains("≥ 5.5"));
    }
}
