//! Pinhole camera calibrations in NAVSIM's convention, their resizing and projection.

/// NAVSIM (nuPlan) camera images: 1920 × 1080 px.
pub const NAVSIM_IMAGE_WIDTH_PX: u32 = 1920;
pub const NAVSIM_IMAGE_HEIGHT_PX: u32 = 1080;
/// NAVSIM's intrinsics (the same for every camera): f = 1545 px, principal point (960, 560) px (c_y is not 540).
pub const NAVSIM_FOCAL_PX: f64 = 1545.0;
pub const NAVSIM_CX_PX: f64 = 960.0;
pub const NAVSIM_CY_PX: f64 = 560.0;
/// The three front cameras in stitching order: front-left, front, front-right.
pub const FRONT_CAMERA_NAMES: [&str; 3] = ["cam_l0", "cam_f0", "cam_r0"];
/// Smallest depth that counts as "in front of the camera" (BEVFormer's 1e-5).
pub const MIN_DEPTH_M: f64 = 1e-5;

/// One camera's calibration for an image of `width_px × height_px`.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraCalibration {
    pub name: String,
    pub width_px: u32,
    pub height_px: u32,
    /// K, in pixels of this image.
    pub intrinsics: [[f64; 3]; 3],
    /// Columns: the camera's x (right), y (down) and z (optical) axes in the ego frame.
    pub sensor2lidar_rotation: [[f64; 3]; 3],
    /// Camera position in the ego frame (rear axle, on the ground), m.
    pub sensor2lidar_translation: [f64; 3],
}

/// Where a point lands in an image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    pub u_px: f64,
    pub v_px: f64,
    pub depth_m: f64,
    /// Depth > [`MIN_DEPTH_M`] and strictly inside the image: 0 < u/W < 1, 0 < v/H < 1.
    pub valid: bool,
}

impl CameraCalibration {
    /// A full-resolution (1920 × 1080) NAVSIM-like camera with zero roll: optical axis at `yaw_deg` (positive to
    /// the left) and `pitch_down_deg`, at `position_m` in the ego frame, with NAVSIM's intrinsics.
    pub fn synthetic(name: &str, yaw_deg: f64, pitch_down_deg: f64, position_m: [f64; 3]) -> Self {
        let (yaw, pitch) = (yaw_deg.to_radians(), pitch_down_deg.to_radians());
        let z = [pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), -pitch.sin()];
        let x = [yaw.sin(), -yaw.cos(), 0.0];
        let y = cross(&z, &x);
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            r[i] = [x[i], y[i], z[i]];
        }
        CameraCalibration {
            name: name.to_string(),
            width_px: NAVSIM_IMAGE_WIDTH_PX,
            height_px: NAVSIM_IMAGE_HEIGHT_PX,
            intrinsics: [[NAVSIM_FOCAL_PX, 0.0, NAVSIM_CX_PX], [0.0, NAVSIM_FOCAL_PX, NAVSIM_CY_PX], [0.0, 0.0, 1.0]],
            sensor2lidar_rotation: r,
            sensor2lidar_translation: position_m,
        }
    }

    /// The calibration of this camera's image resized to `width_px × height_px` (K's rows scaled by the two
    /// factors; the sub-pixel half-pixel term is ignored, as in iPad and BEVFormer).
    pub fn resized(&self, width_px: u32, height_px: u32) -> Self {
        let sx = width_px as f64 / self.width_px as f64;
        let sy = height_px as f64 / self.height_px as f64;
        let mut k = self.intrinsics;
        for c in 0..3 {
            k[0][c] *= sx;
            k[1][c] *= sy;
        }
        CameraCalibration { width_px, height_px, intrinsics: k, ..self.clone() }
    }

    /// `img_from_ego` = K · [Rᵀ | −Rᵀ t] (3 × 4): ego point (x, y, z, 1) → (u·d, v·d, d).
    pub fn img_from_ego(&self) -> [[f64; 4]; 3] {
        let r = &self.sensor2lidar_rotation;
        let t = &self.sensor2lidar_translation;
        // camera_from_ego = [Rᵀ | −Rᵀ t]
        let mut cam_from_ego = [[0.0; 4]; 3];
        for i in 0..3 {
            for j in 0..3 {
                cam_from_ego[i][j] = r[j][i];
            }
            cam_from_ego[i][3] = -(r[0][i] * t[0] + r[1][i] * t[1] + r[2][i] * t[2]);
        }
        let k = &self.intrinsics;
        let mut out = [[0.0; 4]; 3];
        for i in 0..3 {
            for j in 0..4 {
                out[i][j] = (0..3).map(|m| k[i][m] * cam_from_ego[m][j]).sum();
            }
        }
        out
    }

    /// Projects an ego-frame point into this image.
    pub fn project(&self, point_in_ego: [f64; 3]) -> Projection {
        let p = self.img_from_ego();
        let h = [point_in_ego[0], point_in_ego[1], point_in_ego[2], 1.0];
        let row = |i: usize| (0..4).map(|j| p[i][j] * h[j]).sum::<f64>();
        let (ud, vd, d) = (row(0), row(1), row(2));
        let dd = d.max(MIN_DEPTH_M);
        let (u, v) = (ud / dd, vd / dd);
        let (un, vn) = (u / self.width_px as f64, v / self.height_px as f64);
        let valid = d > MIN_DEPTH_M && un > 0.0 && un < 1.0 && vn > 0.0 && vn < 1.0;
        Projection { u_px: u, v_px: v, depth_m: d, valid }
    }

    /// The point's normalised image coordinates (u/W, v/H) in [0, 1]², or `None` when it is behind the camera or
    /// outside the image.
    pub fn project_normalized(&self, point_in_ego: [f64; 3]) -> Option<[f64; 2]> {
        let p = self.project(point_in_ego);
        p.valid.then(|| [p.u_px / self.width_px as f64, p.v_px / self.height_px as f64])
    }

    /// The viewing ray through pixel coordinates (u, v) (pixel centres at +0.5): origin and unit direction in the
    /// ego frame.
    pub fn ray_in_ego(&self, u_px: f64, v_px: f64) -> ([f64; 3], [f64; 3]) {
        let k = &self.intrinsics;
        // K is upper triangular: invert by back substitution.
        let yc = (v_px - k[1][2]) / k[1][1];
        let xc = (u_px - k[0][2] - k[0][1] * yc) / k[0][0];
        let dc = [xc, yc, 1.0];
        let r = &self.sensor2lidar_rotation;
        let mut d = [0.0; 3];
        for i in 0..3 {
            d[i] = r[i][0] * dc[0] + r[i][1] * dc[1] + r[i][2] * dc[2];
        }
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        (self.sensor2lidar_translation, [d[0] / n, d[1] / n, d[2] / n])
    }
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// NAVSIM-like front-left, front and front-right cameras (the order of [`FRONT_CAMERA_NAMES`]) for images resized
/// to `width_px × height_px`: yaw / downward pitch / position of one nuPlan vehicle's CAM_L0, CAM_F0 and CAM_R0
/// (`../shared/notes/s2planner_components.md` §6.3; zero roll), NAVSIM's intrinsics.
pub fn navsim_front_cameras(width_px: u32, height_px: u32) -> [CameraCalibration; 3] {
    [
        CameraCalibration::synthetic(FRONT_CAMERA_NAMES[0], 54.86, 0.84, [1.631, 0.120, 1.481]),
        CameraCalibration::synthetic(FRONT_CAMERA_NAMES[1], -0.44, 1.31, [1.655, -0.012, 1.491]),
        CameraCalibration::synthetic(FRONT_CAMERA_NAMES[2], -55.55, 0.82, [1.618, -0.155, 1.490]),
    ]
    .map(|c| c.resized(width_px, height_px))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_front_camera_matches_navsims_rotation() {
        // CAM_F0's rows from a real log (notes §6.3), within the recipe's 0.4°.
        let want = [[-0.0079, -0.0227, 0.9997], [-0.9999, 0.0075, -0.0077], [-0.0073, -0.9997, -0.0228]];
        let c = CameraCalibration::synthetic("cam_f0", -0.44, 1.31, [1.655, -0.012, 1.491]);
        for i in 0..3 {
            for j in 0..3 {
                assert!((c.sensor2lidar_rotation[i][j] - want[i][j]).abs() < 0.01, "R[{i}][{j}]");
            }
        }
    }

    #[test]
    fn ground_point_ahead_projects_below_the_principal_point() {
        // Notes §6.3: a ground point 10 m ahead lands at v ≈ 800 px at full resolution.
        let c = CameraCalibration::synthetic("cam_f0", -0.44, 1.31, [1.655, -0.012, 1.491]);
        let p = c.project([10.0, 0.0, 0.0]);
        assert!(p.valid && (p.v_px - 800.0).abs() < 40.0, "{p:?}");
    }

    #[test]
    fn resize_scales_pixels_and_keeps_normalised_coordinates() {
        let c = CameraCalibration::synthetic("cam_f0", -0.44, 1.31, [1.655, -0.012, 1.491]);
        let r = c.resized(512, 288);
        let (a, b) = (c.project([15.0, 2.0, 1.0]), r.project([15.0, 2.0, 1.0]));
        assert!((a.u_px / 1920.0 - b.u_px / 512.0).abs() < 1e-12 && (a.v_px / 1080.0 - b.v_px / 288.0).abs() < 1e-12);
    }

    #[test]
    fn ray_through_a_projection_passes_through_the_point() {
        let [_, f, _] = navsim_front_cameras(512, 288);
        let q = [12.0, -1.5, 0.7];
        let p = f.project(q);
        let (o, d) = f.ray_in_ego(p.u_px, p.v_px);
        let t = (q[0] - o[0]) / d[0];
        for i in 0..3 {
            assert!((o[i] + t * d[i] - q[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn side_cameras_see_their_side() {
        let [l, f, r] = navsim_front_cameras(512, 288);
        let left_point = [5.0, 8.0, 1.0];
        assert!(l.project_normalized(left_point).is_some());
        assert!(f.project_normalized(left_point).is_none() && r.project_normalized(left_point).is_none());
        let right_point = [5.0, -8.0, 1.0];
        assert!(r.project_normalized(right_point).is_some() && l.project_normalized(right_point).is_none());
    }
}
