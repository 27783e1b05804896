//! Reference points of the trajectory queries and their projection into the cameras (tensor form of
//! [`crate::cameras::CameraCalibration::project`]).
//!
//! Each waypoint (x, y, ψ) (rear axle, ego frame) gives 5 ground points: the waypoint itself and the four corners
//! of the ego footprint at that pose (front-left, front-right, rear-right, rear-left; footprint centre
//! `(x, y) + r·(cos ψ, sin ψ)`). SCA lifts each to every pillar height: 5 · Z anchors, anchor index
//! `point · Z + z` (the full product, not iPad's paired quirk). A projection is valid when its depth exceeds
//! 1e-5 and it lies strictly inside that camera's own image; coordinates are normalised by that camera's
//! width and height, never by the stitched width.

use tch::{Kind, Tensor};

/// Ground points per waypoint: the waypoint and 4 footprint corners.
pub const POINTS_PER_WAYPOINT: i64 = 5;

/// `traj` `[B, M, L, 3]` → `[B, M·L, 5, 2]` ego-frame (x, y).
pub fn footprint_points(traj: &Tensor, half_length_m: f64, half_width_m: f64, rear_axle_to_centre_m: f64) -> Tensor {
    let s = traj.size();
    let (b, q) = (s[0], s[1] * s[2]);
    let t = traj.view([b, q, 3]);
    let (x, y, h) = (t.select(2, 0), t.select(2, 1), t.select(2, 2));
    let (c, sn) = (h.cos(), h.sin());
    let cx = &x + &c * rear_axle_to_centre_m;
    let cy = &y + &sn * rear_axle_to_centre_m;
    let mut pts = vec![Tensor::stack(&[x.shallow_clone(), y.shallow_clone()], -1)];
    for (lx, ly) in [
        (half_length_m, half_width_m),
        (half_length_m, -half_width_m),
        (-half_length_m, -half_width_m),
        (-half_length_m, half_width_m),
    ] {
        let px = &cx + &c * lx - &sn * ly;
        let py = &cy + &sn * lx + &c * ly;
        pts.push(Tensor::stack(&[px, py], -1));
    }
    Tensor::stack(&pts, 2)
}

/// `[B, Q, P, 2]` ground points → `[B, Q, P·Z, 3]` anchors at the pillar heights (anchor = point · Z + z).
pub fn pillar_anchors(points: &Tensor, heights_m: &[f64]) -> Tensor {
    let s = points.size();
    let (b, q, p) = (s[0], s[1], s[2]);
    let z = heights_m.len() as i64;
    let hz = Tensor::from_slice(&heights_m.iter().map(|&v| v as f32).collect::<Vec<_>>()).to_device(points.device());
    let xy = points.unsqueeze(3).expand([b, q, p, z, 2], false);
    let zz = hz.view([1, 1, 1, z, 1]).expand([b, q, p, z, 1], false);
    Tensor::cat(&[xy, zz], -1).reshape([b, q, p * z, 3])
}

/// Projects `[B, Q, A, 3]` ego points with `img_from_ego` `[B, C, 3, 4]` into images of `width × height` px:
/// normalised (u/W, v/H) `[B, C, Q, A, 2]` and validity `[B, C, Q, A]` (bool).
pub fn project(points: &Tensor, img_from_ego: &Tensor, width_px: f64, height_px: f64) -> (Tensor, Tensor) {
    let s = points.size();
    let (b, q, a) = (s[0], s[1], s[2]);
    let c = img_from_ego.size()[1];
    let hom = Tensor::cat(&[points.shallow_clone(), points.ones_like().narrow(3, 0, 1)], -1).view([b, 1, q * a, 4]);
    let p = hom.matmul(&img_from_ego.transpose(-1, -2)).view([b, c, q, a, 3]);
    let d = p.select(4, 2);
    let dd = d.clamp_min(super::super::cameras::calibration::MIN_DEPTH_M).unsqueeze(-1);
    let scale = Tensor::from_slice(&[width_px as f32, height_px as f32]).to_device(points.device());
    let uv = p.narrow(4, 0, 2) / dd / scale;
    let (u, v) = (uv.select(4, 0), uv.select(4, 1));
    let valid = d
        .gt(super::super::cameras::calibration::MIN_DEPTH_M)
        .logical_and(&u.gt(0.0))
        .logical_and(&u.lt(1.0))
        .logical_and(&v.gt(0.0))
        .logical_and(&v.lt(1.0));
    (uv, valid.to_kind(Kind::Bool))
}

/// A camera-local normalised u of camera `cam` (of `cams`) as a normalised u of the stitched image.
pub fn stitched_u(cam: usize, u: f64, cams: usize) -> f64 {
    (cam as f64 + u) / cams as f64
}
