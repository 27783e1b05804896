//! Renders camera views of a scene from the scene itself: road surface, lane boundaries and object boxes.
//!
//! **A stand-in for real images.** s2sim's scenes (synthetic, Argoverse 2, CommonRoad) carry no camera images,
//! but an image-based planner needs pixels. This renderer ray-casts each pixel of each calibrated camera against
//! (1) the object boxes of the current frame (oriented 3-D boxes standing on the ground, shaded by face) and
//! (2) the ground plane, coloured from a bird's-eye raster of the map in the ego frame (drivable area grey,
//! lane-boundary lines white, everything else green); above the horizon is sky. No texture, lighting model,
//! weather or sensor noise: a planner trained on these views learns the scene's geometry, not real appearance.
//! Scenes that carry real images use those instead (`planner::s2planner`).
//!
//! # Examples
//!
//! ```
//! use planner::cameras::{navsim_front_cameras, render_front_views};
//! use sim::map::Map;
//! use sim::Pose2;
//! let empty = Map::build(vec![], vec![], vec![], vec![]).unwrap();
//! let cams = navsim_front_cameras(64, 32);
//! let views = render_front_views(&Pose2::new(0.0, 0.0, 0.0), &empty, &[], &cams);
//! assert_eq!(views.len(), 3);
//! assert_eq!(views[1].rgb.len(), 64 * 32 * 3);
//! ```

use sim::geometry::Point;
use sim::map::Map;
use sim::scenario::{AgentBox, AgentKind};
use sim::Pose2;

use super::calibration::CameraCalibration;

/// An RGB image, row-major, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Image {
    pub fn new(width: u32, height: u32) -> Image {
        Image { width, height, rgb: vec![0; width as usize * height as usize * 3] }
    }

    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    fn set(&mut self, x: u32, y: u32, c: [u8; 3]) {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.rgb[i..i + 3].copy_from_slice(&c);
    }

    /// Bilinear resize (pixel centres aligned, as `align_corners = false`).
    pub fn resized(&self, width: u32, height: u32) -> Image {
        let mut out = Image::new(width, height);
        if self.width == 0 || self.height == 0 {
            return out;
        }
        let sx = self.width as f64 / width as f64;
        let sy = self.height as f64 / height as f64;
        for y in 0..height {
            let fy = ((y as f64 + 0.5) * sy - 0.5).clamp(0.0, (self.height - 1) as f64);
            let (y0, wy) = (fy.floor() as u32, fy - fy.floor());
            let y1 = (y0 + 1).min(self.height - 1);
            for x in 0..width {
                let fx = ((x as f64 + 0.5) * sx - 0.5).clamp(0.0, (self.width - 1) as f64);
                let (x0, wx) = (fx.floor() as u32, fx - fx.floor());
                let x1 = (x0 + 1).min(self.width - 1);
                let (a, b, c, d) = (self.pixel(x0, y0), self.pixel(x1, y0), self.pixel(x0, y1), self.pixel(x1, y1));
                let mut px = [0u8; 3];
                for k in 0..3 {
                    let top = a[k] as f64 * (1.0 - wx) + b[k] as f64 * wx;
                    let bot = c[k] as f64 * (1.0 - wx) + d[k] as f64 * wx;
                    px[k] = (top * (1.0 - wy) + bot * wy).round().clamp(0.0, 255.0) as u8;
                }
                out.set(x, y, px);
            }
        }
        out
    }
}

/// Images of equal height side by side (left to right).
pub fn stitch(images: &[Image]) -> Image {
    let height = images.first().map(|i| i.height).unwrap_or(0);
    let width = images.iter().map(|i| i.width).sum();
    let mut out = Image::new(width, height);
    for y in 0..height as usize {
        let mut o = y * width as usize * 3;
        for im in images {
            assert_eq!(im.height, height, "stitch: images of different heights");
            let row = y * im.width as usize * 3;
            let n = im.width as usize * 3;
            out.rgb[o..o + n].copy_from_slice(&im.rgb[row..row + n]);
            o += n;
        }
    }
    out
}

/// Colours of the rendered classes.
pub const SKY: [u8; 3] = [150, 190, 235];
pub const OFF_ROAD: [u8; 3] = [86, 120, 66];
pub const ROAD: [u8; 3] = [96, 96, 100];
pub const LANE_LINE: [u8; 3] = [235, 235, 225];

fn object_colour(kind: AgentKind) -> [u8; 3] {
    match kind {
        AgentKind::Vehicle => [40, 80, 200],
        AgentKind::Pedestrian => [220, 40, 40],
        AgentKind::Bicycle => [240, 140, 20],
        AgentKind::TrafficCone => [255, 110, 0],
        AgentKind::Barrier => [230, 210, 40],
        AgentKind::CzoneSign => [200, 60, 200],
        AgentKind::GenericObject => [160, 120, 80],
    }
}

/// The bird's-eye raster of the map around the ego, in the ego frame.
struct GroundRaster {
    x_min_m: f64,
    y_min_m: f64,
    resolution_m: f64,
    cols: usize,
    rows: usize,
    /// 0 off-road, 1 drivable, 2 lane line.
    cells: Vec<u8>,
}

const RASTER_X_M: (f64, f64) = (-10.0, 90.0);
const RASTER_Y_M: (f64, f64) = (-50.0, 50.0);
const RASTER_RESOLUTION_M: f64 = 0.2;
const LANE_LINE_HALF_WIDTH_M: f64 = 0.09;

impl GroundRaster {
    fn new() -> GroundRaster {
        let cols = ((RASTER_X_M.1 - RASTER_X_M.0) / RASTER_RESOLUTION_M).round() as usize;
        let rows = ((RASTER_Y_M.1 - RASTER_Y_M.0) / RASTER_RESOLUTION_M).round() as usize;
        GroundRaster {
            x_min_m: RASTER_X_M.0,
            y_min_m: RASTER_Y_M.0,
            resolution_m: RASTER_RESOLUTION_M,
            cols,
            rows,
            cells: vec![0; cols * rows],
        }
    }

    fn cell(&self, x: f64, y: f64) -> u8 {
        let c = ((x - self.x_min_m) / self.resolution_m).floor();
        let r = ((y - self.y_min_m) / self.resolution_m).floor();
        if c < 0.0 || r < 0.0 || c >= self.cols as f64 || r >= self.rows as f64 {
            return 0;
        }
        self.cells[r as usize * self.cols + c as usize]
    }

    /// Even-odd scanline fill of a ring (ego frame) with `value` (only raises cells: lines stay over road).
    fn fill(&mut self, ring: &[Point], value: u8) {
        if ring.len() < 3 {
            return;
        }
        let mut xs = Vec::new();
        for r in 0..self.rows {
            let y = self.y_min_m + (r as f64 + 0.5) * self.resolution_m;
            xs.clear();
            for i in 0..ring.len() {
                let (a, b) = (&ring[i], &ring[(i + 1) % ring.len()]);
                if (a.y <= y) != (b.y <= y) {
                    xs.push(a.x + (y - a.y) / (b.y - a.y) * (b.x - a.x));
                }
            }
            xs.sort_by(|a, b| a.total_cmp(b));
            for pair in xs.chunks_exact(2) {
                let c0 = ((pair[0] - self.x_min_m) / self.resolution_m - 0.5).ceil().max(0.0) as usize;
                let c1 = ((pair[1] - self.x_min_m) / self.resolution_m - 0.5).floor();
                if c1 < 0.0 {
                    continue;
                }
                let c1 = (c1 as usize).min(self.cols.saturating_sub(1));
                for c in c0..=c1.max(c0).min(self.cols - 1) {
                    if c <= c1 {
                        let cell = &mut self.cells[r * self.cols + c];
                        *cell = (*cell).max(value);
                    }
                }
            }
        }
    }

    /// Marks the cells within [`LANE_LINE_HALF_WIDTH_M`] of a segment as lane line.
    fn line(&mut self, a: &Point, b: &Point) {
        let len = ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt();
        let steps = (len / (0.5 * self.resolution_m)).ceil().max(1.0) as usize;
        let reach = (LANE_LINE_HALF_WIDTH_M / self.resolution_m).ceil() as isize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (a.x + t * (b.x - a.x), a.y + t * (b.y - a.y));
            let c = ((x - self.x_min_m) / self.resolution_m).floor() as isize;
            let r = ((y - self.y_min_m) / self.resolution_m).floor() as isize;
            for dr in -reach..=reach {
                for dc in -reach..=reach {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= self.rows as isize || cc >= self.cols as isize {
                        continue;
                    }
                    let cx = self.x_min_m + (cc as f64 + 0.5) * self.resolution_m;
                    let cy = self.y_min_m + (rr as f64 + 0.5) * self.resolution_m;
                    if sim::geometry::point_segment_distance(&Point::new(cx, cy), a, b) <= LANE_LINE_HALF_WIDTH_M {
                        self.cells[rr as usize * self.cols + cc as usize] = 2;
                    }
                }
            }
        }
    }
}

fn to_ego(world_from_ego: &Pose2, point_in_world: &Point) -> Point {
    sim::frame::point_in_ego(world_from_ego, point_in_world)
}

fn raster_of(world_from_ego: &Pose2, map: &Map) -> GroundRaster {
    let mut g = GroundRaster::new();
    let ego_ring = |ring: &[Point]| ring.iter().map(|p| to_ego(world_from_ego, p)).collect::<Vec<_>>();
    let areas = map
        .roadblocks
        .iter()
        .map(|rb| &rb.polygon)
        .chain(map.roadblocks.iter().flat_map(|rb| rb.lanes.iter().map(|l| &l.polygon)))
        .chain(map.intersections.iter().map(|a| &a.polygon))
        .chain(map.carparks.iter().map(|a| &a.polygon));
    for poly in areas {
        g.fill(&ego_ring(poly.ring()), 1);
    }
    // Lane boundaries: the lane polygon's edges that run along the lane (not its end caps), i.e. whose direction
    // is within 45° of the nearest baseline segment's. Lane connectors (inside intersections) get none.
    for rb in map.roadblocks.iter().filter(|rb| !rb.connector) {
        for lane in &rb.lanes {
            let base = ego_ring(lane.baseline_points());
            if base.len() < 2 {
                continue;
            }
            let ring = ego_ring(lane.polygon.ring());
            for i in 0..ring.len() {
                let (a, b) = (&ring[i], &ring[(i + 1) % ring.len()]);
                let (ex, ey) = (b.x - a.x, b.y - a.y);
                let el = (ex * ex + ey * ey).sqrt();
                if el < 1e-6 {
                    continue;
                }
                let mid = Point::new(0.5 * (a.x + b.x), 0.5 * (a.y + b.y));
                let k = (0..base.len() - 1)
                    .min_by(|&i, &j| {
                        let di = sim::geometry::point_segment_distance(&mid, &base[i], &base[i + 1]);
                        let dj = sim::geometry::point_segment_distance(&mid, &base[j], &base[j + 1]);
                        di.total_cmp(&dj)
                    })
                    .unwrap_or(0);
                let (bx, by) = (base[k + 1].x - base[k].x, base[k + 1].y - base[k].y);
                let bl = (bx * bx + by * by).sqrt();
                if bl > 1e-6 && (ex * bx + ey * by).abs() / (el * bl) > std::f64::consts::FRAC_1_SQRT_2 {
                    g.line(a, b);
                }
            }
        }
    }
    g
}

/// An object box in the ego frame, ready for ray tests.
struct BoxInEgo {
    centre: [f64; 3],
    cos: f64,
    sin: f64,
    half: [f64; 3],
    colour: [u8; 3],
}

fn boxes_of(world_from_ego: &Pose2, agents: &[AgentBox]) -> Vec<BoxInEgo> {
    agents
        .iter()
        .filter(|a| a.length > 0.0 && a.width > 0.0)
        .map(|a| {
            let c = to_ego(world_from_ego, &Point::new(a.x, a.y));
            let yaw = a.heading - world_from_ego.heading;
            let h = if a.height > 0.0 { a.height } else { 1.5 };
            BoxInEgo {
                centre: [c.x, c.y, 0.5 * h],
                cos: yaw.cos(),
                sin: yaw.sin(),
                half: [0.5 * a.length, 0.5 * a.width, 0.5 * h],
                colour: object_colour(a.kind),
            }
        })
        .collect()
}

/// Slab test: the ray's entry distance into the box and the entry face's axis, if it hits.
fn ray_box(o: &[f64; 3], d: &[f64; 3], b: &BoxInEgo) -> Option<(f64, usize)> {
    let (px, py, pz) = (o[0] - b.centre[0], o[1] - b.centre[1], o[2] - b.centre[2]);
    let lo = [px * b.cos + py * b.sin, -px * b.sin + py * b.cos, pz];
    let ld = [d[0] * b.cos + d[1] * b.sin, -d[0] * b.sin + d[1] * b.cos, d[2]];
    let (mut t0, mut t1, mut axis) = (0.0f64, f64::INFINITY, 0usize);
    for k in 0..3 {
        if ld[k].abs() < 1e-12 {
            if lo[k].abs() > b.half[k] {
                return None;
            }
            continue;
        }
        let (mut a, mut c) = ((-b.half[k] - lo[k]) / ld[k], (b.half[k] - lo[k]) / ld[k]);
        if a > c {
            std::mem::swap(&mut a, &mut c);
        }
        if a > t0 {
            t0 = a;
            axis = k;
        }
        t1 = t1.min(c);
        if t0 > t1 {
            return None;
        }
    }
    (t0 > 0.0).then_some((t0, axis))
}

fn shade(c: [u8; 3], f: f64) -> [u8; 3] {
    c.map(|v| (v as f64 * f).round().clamp(0.0, 255.0) as u8)
}

/// Renders one image per camera of the scene seen from `world_from_ego` (the ego's rear-axle pose): the map's
/// drivable area and lane boundaries on the ground, `agents` (world frame) as boxes.
pub fn render_front_views(
    world_from_ego: &Pose2,
    map: &Map,
    agents: &[AgentBox],
    cameras: &[CameraCalibration],
) -> Vec<Image> {
    let ground = raster_of(world_from_ego, map);
    let boxes = boxes_of(world_from_ego, agents);
    cameras.iter().map(|cam| render_one(cam, &ground, &boxes)).collect()
}

fn render_one(cam: &CameraCalibration, ground: &GroundRaster, boxes: &[BoxInEgo]) -> Image {
    let mut img = Image::new(cam.width_px, cam.height_px);
    for v in 0..cam.height_px {
        for u in 0..cam.width_px {
            let (o, d) = cam.ray_in_ego(u as f64 + 0.5, v as f64 + 0.5);
            let t_ground = if d[2] < -1e-9 { -o[2] / d[2] } else { f64::INFINITY };
            let mut best: Option<(f64, usize, [u8; 3])> = None;
            for b in boxes {
                if let Some((t, axis)) = ray_box(&o, &d, b) {
                    if t < t_ground && best.is_none_or(|(bt, _, _)| t < bt) {
                        best = Some((t, axis, b.colour));
                    }
                }
            }
            let colour = if let Some((_, axis, c)) = best {
                shade(c, [0.75, 0.9, 1.0][axis])
            } else if t_ground.is_finite() && t_ground < 200.0 {
                let (x, y) = (o[0] + t_ground * d[0], o[1] + t_ground * d[1]);
                match ground.cell(x, y) {
                    2 => LANE_LINE,
                    1 => ROAD,
                    _ => OFF_ROAD,
                }
            } else {
                SKY
            };
            img.set(u, v, colour);
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cameras::navsim_front_cameras;

    fn straight_road() -> Map {
        let j = serde_json::json!({
            "schema": "s2sim-scenario/1", "token": "t",
            "ego": {"x": 0.0, "y": 0.0, "heading": 0.0, "vx": 0.0, "vy": 0.0, "ax": 0.0, "ay": 0.0},
            "map": {"drivable_areas": [{"id": "road", "type": "roadblock", "polygon": [[-50.0, -4.0], [200.0, -4.0], [200.0, 4.0], [-50.0, 4.0]]}],
                    "route_centerline": [[-50.0, 0.0], [200.0, 0.0]], "speed_limit_mps": 12.0},
            "agents": {"frames": (0..11).map(|k| serde_json::json!({"time_s": k as f64 * 0.5, "boxes": []})).collect::<Vec<_>>()},
            "candidates": [], "reference": {"mode": "pdm_closed"}
        });
        sim::format::parse_scenario(j.to_string().as_bytes()).unwrap().map
    }

    #[test]
    fn road_below_sky_above_and_a_car_ahead_in_the_front_view() {
        let map = straight_road();
        let car = AgentBox {
            id: "car".into(),
            kind: AgentKind::Vehicle,
            x: 15.0,
            y: 0.0,
            heading: 0.0,
            length: 4.5,
            width: 2.0,
            height: 1.6,
            vx: 0.0,
            vy: 0.0,
        };
        let cams = navsim_front_cameras(128, 72);
        let ego = Pose2::new(0.0, 0.0, 0.0);
        let empty = render_front_views(&ego, &map, &[], &cams);
        let with_car = render_front_views(&ego, &map, &[car], &cams);
        let f = &empty[1];
        assert_eq!(f.pixel(64, 2), SKY);
        assert_eq!(f.pixel(64, 70), ROAD);
        // The car (blue, shaded) sits in the middle of the front view, just below the horizon.
        let p = with_car[1].pixel(64, 40);
        assert!(p[2] > p[0] && p[2] > 100, "{p:?}");
        assert_ne!(with_car[1], empty[1]);
        // The side views do not see it.
        assert_eq!(with_car[0], empty[0]);
        assert_eq!(with_car[2], empty[2]);
        // Rendering is deterministic.
        assert_eq!(render_front_views(&ego, &map, &[], &cams), empty);
    }

    #[test]
    fn stitch_and_resize() {
        let mut a = Image::new(2, 1);
        a.set(0, 0, [1, 2, 3]);
        let b = Image::new(3, 1);
        let s = stitch(&[a.clone(), b]);
        assert_eq!((s.width, s.height), (5, 1));
        assert_eq!(s.pixel(0, 0), [1, 2, 3]);
        let r = a.resized(4, 2);
        assert_eq!((r.width, r.height), (4, 2));
        assert_eq!(r.pixel(0, 0), [1, 2, 3]);
    }
}
