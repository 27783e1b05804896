//! NAVSIM's `PDMPath` (spec §4.3): a discrete path of poses with cumulative-distance progress, linear interpolation
//! on progress and a fast vertex substring.
//!
//! * headings are `np.unwrap`ped once at construction and wrapped back (`atan2(sin, cos)`) after interpolation;
//! * progress = cumulative Euclidean distance between consecutive vertices (duplicated vertices give repeated
//!   progress values, which scipy's `interp1d` handles with a left `searchsorted`);
//! * `interpolate` clips its query to `[1e-5, length]` and replaces NaN by 0;
//! * `substring(a, b)` returns the *vertices* whose progress lies in `[a, b]` when there are at least two of them,
//!   else shapely's `ops.substring` (interpolated end points).

use sim::angle::{normalize_angle, unwrap};
use sim::geometry::{dist, Point, Polyline};
use sim::Pose2;

/// A path PDM-Closed follows.
#[derive(Clone, Debug)]
pub struct PdmPath {
    discrete: Vec<Pose2>,
    xs: Vec<f64>,
    ys: Vec<f64>,
    headings_unwrapped: Vec<f64>,
    progress: Vec<f64>,
    line: Polyline,
}

/// What `PDMPath.substring` returns.
#[derive(Clone, Debug, PartialEq)]
pub enum Substring {
    /// A line string (its coordinates, possibly with repeated points).
    Line(Vec<Point>),
    /// shapely's degenerate case (start == end): a single point.
    Point(Point),
}

impl PdmPath {
    /// Builds the path from discrete poses (≥ 2).
    pub fn new(discrete: &[Pose2]) -> PdmPath {
        let xs: Vec<f64> = discrete.iter().map(|p| p.x).collect();
        let ys: Vec<f64> = discrete.iter().map(|p| p.y).collect();
        let mut headings_unwrapped: Vec<f64> = discrete.iter().map(|p| p.heading).collect();
        unwrap(&mut headings_unwrapped);
        // calculate_progress: np.append(0, norm(diff)) then cumsum.
        let mut progress = Vec::with_capacity(discrete.len());
        let mut s = 0.0;
        for i in 0..discrete.len() {
            if i > 0 {
                let dx = xs[i] - xs[i - 1];
                let dy = ys[i] - ys[i - 1];
                s += (dx * dx + dy * dy).sqrt();
            }
            progress.push(s);
        }
        let line = Polyline::new(discrete.iter().map(|p| Point::new(p.x, p.y)).collect());
        PdmPath { discrete: discrete.to_vec(), xs, ys, headings_unwrapped, progress, line }
    }

    /// The poses the path was built from.
    pub fn discrete(&self) -> &[Pose2] {
        &self.discrete
    }

    /// Cumulative progress at each vertex.
    pub fn progress(&self) -> &[f64] {
        &self.progress
    }

    /// The path as a polyline (shapely `LineString`).
    pub fn line(&self) -> &Polyline {
        &self.line
    }

    /// Total length (`progress[-1]`).
    pub fn length(&self) -> f64 {
        self.progress.last().copied().unwrap_or(0.0)
    }

    /// shapely `LineString.project`.
    pub fn project(&self, p: &Point) -> f64 {
        self.line.project(p)
    }

    /// `PDMPath.interpolate([d], as_array=True)[0]`.
    pub fn interpolate(&self, distance: f64) -> Pose2 {
        // np.clip(d, 1e-5, length): maximum then minimum.
        let d = distance.max(1e-5).min(self.length());
        let n = self.progress.len();
        if n < 2 {
            return Pose2::new(self.xs[0], self.ys[0], normalize_angle(self.headings_unwrapped[0]));
        }
        // scipy interp1d (linear): searchsorted left, clip to [1, n−1].
        let pos = self.progress.partition_point(|&x| x < d);
        let hi = pos.clamp(1, n - 1);
        let lo = hi - 1;
        let dx = self.progress[hi] - self.progress[lo];
        let t = d - self.progress[lo];
        let lerp = |ylo: f64, yhi: f64| (yhi - ylo) / dx * t + ylo;
        let x = lerp(self.xs[lo], self.xs[hi]);
        let y = lerp(self.ys[lo], self.ys[hi]);
        let h = normalize_angle(lerp(self.headings_unwrapped[lo], self.headings_unwrapped[hi]));
        let nan0 = |v: f64| if v.is_nan() { 0.0 } else { v };
        Pose2::new(nan0(x), nan0(y), nan0(h))
    }

    /// `PDMPath.substring(start, end)`.
    pub fn substring(&self, start: f64, end: f64) -> Substring {
        let length = self.length();
        let a = start.max(0.0).min(length);
        let b = end.max(0.0).min(length);
        let coords: Vec<Point> = (0..self.progress.len())
            .filter(|&i| a <= self.progress[i] && self.progress[i] <= b)
            .map(|i| Point::new(self.xs[i], self.ys[i]))
            .collect();
        if coords.len() > 1 {
            return Substring::Line(coords);
        }
        shapely_substring(self.line.points(), a, b)
    }
}

/// shapely `LineString.interpolate(d)` (GEOS `LengthIndexedLine::extractPoint`), for 0 ≤ d ≤ length.
pub fn line_interpolate(points: &[Point], d: f64) -> Point {
    if points.is_empty() {
        return Point::new(f64::NAN, f64::NAN);
    }
    if d <= 0.0 {
        return points[0];
    }
    let mut start = 0.0;
    for w in points.windows(2) {
        let seg = dist(&w[0], &w[1]);
        if d <= start + seg && seg > 0.0 {
            let frac = (d - start) / seg;
            return Point::new(w[0].x + frac * (w[1].x - w[0].x), w[0].y + frac * (w[1].y - w[0].y));
        }
        start += seg;
    }
    points[points.len() - 1]
}

/// shapely 2 `ops.substring(line, start, end)` for 0 ≤ start ≤ end ≤ length.
fn shapely_substring(points: &[Point], start: f64, end: f64) -> Substring {
    let length: f64 = points.windows(2).map(|w| dist(&w[0], &w[1])).sum();
    if start == end {
        return Substring::Point(line_interpolate(points, start));
    }
    if start >= length && end >= length {
        return Substring::Point(line_interpolate(points, length));
    }
    let mut out = vec![line_interpolate(points, start)];
    let mut current = 0.0;
    for w in points.windows(2) {
        if start < current && current < end {
            out.push(w[0]);
        } else if current >= end {
            break;
        }
        let dx = w[1].x - w[0].x;
        let dy = w[1].y - w[0].y;
        current += (dx * dx + dy * dy).sqrt();
    }
    out.push(line_interpolate(points, end));
    Substring::Line(out)
}

/// NAVSIM `parallel_discrete_path`: every vertex moved by `offset` along heading + π/2 (positive = left); headings
/// kept.
pub fn parallel_discrete_path(discrete: &[Pose2], offset: f64) -> Vec<Pose2> {
    discrete
        .iter()
        .map(|s| {
            let theta = s.heading + std::f64::consts::PI / 2.0;
            Pose2::new(s.x + theta.cos() * offset, s.y + theta.sin() * offset, s.heading)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight() -> PdmPath {
        PdmPath::new(&[
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(1.0, 0.0, 0.0),
            Pose2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2),
            Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2),
            Pose2::new(1.0, 5.0, std::f64::consts::FRAC_PI_2),
        ])
    }

    #[test]
    fn progress_and_interpolation() {
        let p = straight();
        assert_eq!(p.progress(), &[0.0, 1.0, 1.0, 3.0, 6.0]);
        assert_eq!(p.length(), 6.0);
        // Clipped below to 1e-5.
        let a = p.interpolate(-3.0);
        assert_eq!((a.x, a.y, a.heading), (1e-5, 0.0, 0.0));
        // Clipped above to the length.
        let b = p.interpolate(10.0);
        assert_eq!((b.x, b.y), (1.0, 5.0));
        // Exactly at a repeated progress value: searchsorted left takes the segment ending there.
        let c = p.interpolate(1.0);
        assert_eq!((c.x, c.y, c.heading), (1.0, 0.0, 0.0));
        // Inside the segment after the duplicate.
        let d = p.interpolate(2.0);
        assert_eq!((d.x, d.y), (1.0, 1.0));
        assert!((d.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    }

    #[test]
    fn heading_unwrapped_then_wrapped() {
        let pi = std::f64::consts::PI;
        let p = PdmPath::new(&[Pose2::new(0.0, 0.0, pi - 0.1), Pose2::new(-1.0, 0.0, -pi + 0.1)]);
        let m = p.interpolate(0.5);
        // Halfway between π−0.1 and π+0.1 (unwrapped) is π, wrapped by atan2 to ±π.
        assert!((m.heading.abs() - pi).abs() < 1e-12);
    }

    #[test]
    fn substring_vertices_or_shapely() {
        let p = straight();
        // ≥ 2 vertices inside [0.5, 3.0]: the vertices (1,0), (1,0), (1,2).
        assert_eq!(
            p.substring(0.5, 3.0),
            Substring::Line(vec![Point::new(1.0, 0.0), Point::new(1.0, 0.0), Point::new(1.0, 2.0)])
        );
        // Fewer than 2 vertices in [3.5, 5.0]: shapely's substring with interpolated ends.
        assert_eq!(p.substring(3.5, 5.0), Substring::Line(vec![Point::new(1.0, 2.5), Point::new(1.0, 4.0)]));
        // Clipped to the length; start == end → a point.
        assert_eq!(p.substring(7.0, 9.0), Substring::Point(Point::new(1.0, 5.0)));
        // Only the last vertex inside: shapely from 5.5 to 6.
        assert_eq!(p.substring(5.5, 100.0), Substring::Line(vec![Point::new(1.0, 4.5), Point::new(1.0, 5.0)]));
    }

    #[test]
    fn parallel_offsets_left_positive() {
        let q = parallel_discrete_path(&[Pose2::new(0.0, 0.0, 0.0)], 1.0);
        assert!(q[0].x.abs() < 1e-15 && (q[0].y - 1.0).abs() < 1e-15);
    }
}
