//! Planar geometry of the generator: poses, reference paths made of lines and arcs, and lanes / roadblocks built
//! as offsets of a path (lane polygon = left boundary + reversed right boundary).

use std::f64::consts::PI;

use sim::format::{RawLane, RawRoadblock};

/// Largest spacing of centerline and boundary vertices, metres.
pub const STATION_STEP_M: f64 = 1.5;

/// A planar pose: position and heading (rad, counter-clockwise from +x).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub h: f64,
}

impl Pose {
    pub fn new(x: f64, y: f64, h: f64) -> Pose {
        Pose { x, y, h }
    }

    /// The point `fwd` metres ahead and `left` metres to the left of this pose.
    pub fn point(&self, fwd: f64, left: f64) -> [f64; 2] {
        let (s, c) = self.h.sin_cos();
        [self.x + fwd * c - left * s, self.y + fwd * s + left * c]
    }

    /// `other` expressed in this pose's frame (heading wrapped to (−π, π]).
    pub fn relative(&self, other: &Pose) -> Pose {
        let (x, y) = sim::frame::xy_in_ego(&sim::Pose2::new(self.x, self.y, self.h), other.x, other.y);
        Pose::new(x, y, wrap(other.h - self.h))
    }
}

/// Wraps an angle to (−π, π] (sim's `wrap_remainder`).
pub fn wrap(a: f64) -> f64 {
    sim::angle::wrap_remainder(a)
}

/// Rotates a point about the origin.
pub fn rot(theta: f64, p: [f64; 2]) -> [f64; 2] {
    let (s, c) = theta.sin_cos();
    [p[0] * c - p[1] * s, p[0] * s + p[1] * c]
}

#[derive(Clone, Debug)]
struct Seg {
    s0: f64,
    len: f64,
    /// Signed curvature, 1/m (> 0 turns left).
    k: f64,
    start: Pose,
}

fn seg_pose(seg: &Seg, u: f64) -> Pose {
    let p = seg.start;
    if seg.k == 0.0 {
        let (s, c) = p.h.sin_cos();
        Pose::new(p.x + u * c, p.y + u * s, p.h)
    } else {
        let h = p.h + seg.k * u;
        Pose::new(p.x + (h.sin() - p.h.sin()) / seg.k, p.y - (h.cos() - p.h.cos()) / seg.k, h)
    }
}

/// A reference path: a start pose followed by straight lines and circular arcs, parametrised by arc length.
/// Outside `[0, length]` it continues straight along its end headings.
#[derive(Clone, Debug)]
pub struct Path {
    start: Pose,
    segs: Vec<Seg>,
}

impl Path {
    pub fn new(x: f64, y: f64, h: f64) -> Path {
        Path { start: Pose::new(x, y, h), segs: Vec::new() }
    }

    pub fn length(&self) -> f64 {
        self.segs.last().map(|s| s.s0 + s.len).unwrap_or(0.0)
    }

    pub fn end_pose(&self) -> Pose {
        self.segs.last().map(|s| seg_pose(s, s.len)).unwrap_or(self.start)
    }

    fn push(mut self, len: f64, k: f64) -> Path {
        assert!(len > 0.0 && len.is_finite(), "segment length must be positive");
        let s0 = self.length();
        let start = self.end_pose();
        self.segs.push(Seg { s0, len, k, start });
        self
    }

    /// Appends a straight line.
    pub fn line(self, len: f64) -> Path {
        self.push(len, 0.0)
    }

    /// Appends a circular arc of `radius` turning by `angle` (rad, > 0 left).
    pub fn arc(self, radius: f64, angle: f64) -> Path {
        self.push(radius * angle.abs(), angle.signum() / radius)
    }

    fn seg_at(&self, s: f64) -> Option<&Seg> {
        if self.segs.is_empty() || s < 0.0 || s > self.length() {
            return None;
        }
        self.segs.iter().rev().find(|g| g.s0 <= s)
    }

    /// The pose at arc length `s`.
    pub fn pose(&self, s: f64) -> Pose {
        match self.seg_at(s) {
            Some(g) => seg_pose(g, s - g.s0),
            None if s < 0.0 || self.segs.is_empty() => {
                let p = self.start;
                let q = p.point(s, 0.0);
                Pose::new(q[0], q[1], p.h)
            }
            None => {
                let p = self.end_pose();
                let q = p.point(s - self.length(), 0.0);
                Pose::new(q[0], q[1], p.h)
            }
        }
    }

    /// Signed curvature at arc length `s` (0 outside the path).
    pub fn curvature(&self, s: f64) -> f64 {
        self.seg_at(s).map(|g| g.k).unwrap_or(0.0)
    }

    /// The point at arc length `s`, offset `d` to the left.
    pub fn point(&self, s: f64, d: f64) -> [f64; 2] {
        self.pose(s).point(0.0, d)
    }

    /// The parallel path `d` metres to the left (arcs keep their centres).
    pub fn offset(&self, d: f64) -> Path {
        let q = self.start.point(0.0, d);
        let mut p = Path::new(q[0], q[1], self.start.h);
        for g in &self.segs {
            let f = 1.0 - g.k * d;
            assert!(f > 0.0, "offset beyond an arc's centre");
            p = p.push(g.len * f, g.k / f);
        }
        p
    }

    /// The same curve driven the other way: arc length `s` here is `length − s` there, left offsets flip sign.
    pub fn reversed(&self) -> Path {
        let e = self.end_pose();
        let mut p = Path::new(e.x, e.y, wrap(e.h + PI));
        for g in self.segs.iter().rev() {
            p = p.push(g.len, -g.k);
        }
        p
    }
}

/// Stations from `s0` to `s1` (both included) at most [`STATION_STEP_M`] apart, evenly spaced.
pub fn stations(s0: f64, s1: f64) -> Vec<f64> {
    let n = ((s1 - s0) / STATION_STEP_M).ceil().max(1.0) as usize;
    (0..=n).map(|i| s0 + (s1 - s0) * i as f64 / n as f64).collect()
}

/// The polyline at left offset `d` over `stations`.
pub fn offset_line(path: &Path, st: &[f64], d: f64) -> Vec<[f64; 2]> {
    st.iter().map(|&s| path.point(s, d)).collect()
}

/// The ring between left offsets `d_lo` < `d_hi` over `[s0, s1]`: the `d_hi` boundary forwards, then the `d_lo`
/// boundary backwards (for a lane: left boundary + reversed right boundary).
pub fn band_polygon(path: &Path, s0: f64, s1: f64, d_lo: f64, d_hi: f64) -> Vec<[f64; 2]> {
    let st = stations(s0, s1);
    let mut ring = offset_line(path, &st, d_hi);
    let mut right = offset_line(path, &st, d_lo);
    right.reverse();
    ring.extend(right);
    ring
}

/// A lane of width `w` centred `d` to the left of `path`, over `[s0, s1]`, in the path's direction.
#[allow(clippy::too_many_arguments)]
pub fn lane(
    id: &str,
    path: &Path,
    s0: f64,
    s1: f64,
    d: f64,
    w: f64,
    speed_limit_mps: Option<f64>,
    outgoing: Vec<String>,
) -> RawLane {
    RawLane {
        id: id.to_string(),
        polygon: band_polygon(path, s0, s1, d - w / 2.0, d + w / 2.0),
        centerline: offset_line(path, &stations(s0, s1), d),
        speed_limit_mps,
        outgoing,
    }
}

/// A roadblock (or connector) whose polygon is the band `[d_lo, d_hi]` of `path` over `[s0, s1]`.
#[allow(clippy::too_many_arguments)]
pub fn roadblock(
    id: &str,
    connector: bool,
    path: &Path,
    s0: f64,
    s1: f64,
    d_lo: f64,
    d_hi: f64,
    lanes: Vec<RawLane>,
) -> RawRoadblock {
    RawRoadblock { id: id.to_string(), connector, polygon: band_polygon(path, s0, s1, d_lo, d_hi), lanes }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arcs_offsets_and_reversal_agree() {
        let p = Path::new(1.0, 2.0, 0.3).line(10.0).arc(20.0, -PI / 2.0).line(5.0);
        assert!((p.length() - (15.0 + 10.0 * PI)).abs() < 1e-12);
        let e = p.end_pose();
        assert!((wrap(e.h - (0.3 - PI / 2.0))).abs() < 1e-12);
        // A right turn's left offset is on the outside: longer.
        let o = p.offset(2.0);
        assert!((o.length() - (15.0 + 22.0 * PI / 2.0)).abs() < 1e-9);
        let q = o.end_pose();
        let want = p.end_pose().point(0.0, 2.0);
        assert!((q.x - want[0]).abs() < 1e-9 && (q.y - want[1]).abs() < 1e-9);
        let r = p.reversed();
        for s in [0.0, 3.0, 12.0, 20.0, p.length()] {
            let a = p.point(s, 1.0);
            let b = r.point(p.length() - s, -1.0);
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9, "s = {s}");
        }
    }

    #[test]
    fn relative_pose_inverts_compose() {
        let a = Pose::new(3.0, -1.0, 2.0);
        let b = a.point(4.0, 1.5);
        let r = a.relative(&Pose::new(b[0], b[1], 2.5));
        assert!((r.x - 4.0).abs() < 1e-12 && (r.y - 1.5).abs() < 1e-12 && (r.h - 0.5).abs() < 1e-12);
    }
}
