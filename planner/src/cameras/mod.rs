//! Cameras for image-based planners: NAVSIM-like calibrations ([`calibration`]) and a renderer that draws the
//! three front views of a scene from the scene itself ([`render`]), for scenes that carry no images.
//!
//! # Frames
//!
//! The ego ("lidar") frame of NAVSIM and nuPlan: origin at the rear axle on the ground, x forward, y left, z up.
//! A camera frame: x to the right in the image, y down, z along the optical axis. `sensor2lidar_rotation` maps
//! camera axes into the ego frame (its columns are the camera axes written in ego coordinates) and
//! `sensor2lidar_translation` is the camera position in the ego frame, so `ego_from_camera` is `[R | t]` and
//! `img_from_ego = K · [Rᵀ | −Rᵀ t]` (NAVSIM's `navsim/visualization/camera.py`, iPad's `lidar2img`).
//!
//! # Examples
//!
//! ```
//! use planner::cameras::calibration::navsim_front_cameras;
//! let [left, front, right] = navsim_front_cameras(512, 288);
//! // A point 20 m straight ahead, 1.5 m up, lands near the centre of the front image…
//! let uv = front.project_normalized([20.0, 0.0, 1.5]).expect("in view");
//! assert!((uv[0] - 0.5).abs() < 0.02);
//! // …and outside the side cameras; a point behind the car is seen by none.
//! assert!(left.project_normalized([20.0, 0.0, 1.5]).is_none() && right.project_normalized([20.0, 0.0, 1.5]).is_none());
//! assert!(front.project_normalized([-10.0, 0.0, 1.0]).is_none());
//! ```

pub mod calibration;
pub mod render;

pub use calibration::{navsim_front_cameras, CameraCalibration, FRONT_CAMERA_NAMES};
pub use render::{render_front_views, stitch, Image};
