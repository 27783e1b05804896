//! Synthetic training scenes for the learned planners' tests and examples.
//!
//! One scheme, shared by every test that trains: the ego at the origin of its own frame, heading `heading_rad` in
//! the world, at `speed_mps` on a wide straight road (a rectangle around the route centerline), a straight 2 Hz
//! history at the same speed, and an `expert` candidate that follows an arc whose curvature depends on the driving
//! command (left `+curvature_per_m`, straight 0, right `−curvature_per_m`), at the current speed — so a model that
//! reads the command and the speed can learn it. Optionally one parked car beside the road.
//!
//! # Examples
//!
//! ```
//! use planner::training_scenes::ArcScene;
//! let s = ArcScene::new("s000", "log0", 6.0, "left").scenario();
//! assert_eq!(s.candidates[0].name, "expert");
//! ```

use serde_json::{json, Value};
use sim::Scenario;

/// The parameters of one scene (see the module doc); [`ArcScene::new`] gives the defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct ArcScene {
    pub token: String,
    pub log_id: String,
    pub speed_mps: f64,
    /// `left`, `straight` or `right`.
    pub command: String,
    /// The expert's curvature for `left` (its negative for `right`).
    pub curvature_per_m: f64,
    /// The ego heading in the world (the road is rotated with it).
    pub heading_rad: f64,
    /// The road: from `road_from_m` to `road_to_m` along the route, `road_half_width_m` either side.
    pub road_from_m: f64,
    pub road_to_m: f64,
    pub road_half_width_m: f64,
    /// A parked 4.5 × 2 m car at (x, y) in the ego frame, heading 0, in every frame.
    pub parked_car_m: Option<[f64; 2]>,
}

impl ArcScene {
    /// Heading 0, curvature 0.03 /m, road from −100 to 200 m and 100 m either side, no car.
    pub fn new(token: impl Into<String>, log_id: impl Into<String>, speed_mps: f64, command: &str) -> Self {
        ArcScene {
            token: token.into(),
            log_id: log_id.into(),
            speed_mps,
            command: command.into(),
            curvature_per_m: 0.03,
            heading_rad: 0.0,
            road_from_m: -100.0,
            road_to_m: 200.0,
            road_half_width_m: 100.0,
            parked_car_m: None,
        }
    }

    /// The scene as `s2sim-scenario/1` JSON.
    pub fn json(&self) -> Value {
        let v = self.speed_mps;
        let kappa = match self.command.as_str() {
            "left" => self.curvature_per_m,
            "right" => -self.curvature_per_m,
            _ => 0.0,
        };
        let heading = self.heading_rad;
        let (s, c) = heading.sin_cos();
        let w = |x: f64, y: f64| [x * c - y * s, x * s + y * c];
        let (a, b, h) = (self.road_from_m, self.road_to_m, self.road_half_width_m);
        let road: Vec<[f64; 2]> = [[a, -h], [b, -h], [b, h], [a, h]].iter().map(|p| w(p[0], p[1])).collect();
        let centerline: Vec<[f64; 2]> = [[a, 0.0], [b, 0.0]].iter().map(|p| w(p[0], p[1])).collect();
        let expert: Vec<[f64; 3]> = (1..=8)
            .map(|k| {
                let d = v * 0.5 * k as f64;
                if kappa == 0.0 {
                    [d, 0.0, 0.0]
                } else {
                    [(kappa * d).sin() / kappa, (1.0 - (kappa * d).cos()) / kappa, kappa * d]
                }
            })
            .collect();
        let hist: Vec<[f64; 3]> = (0..4)
            .map(|k| {
                let p = w(-((3 - k) as f64) * 0.5 * v, 0.0);
                [p[0], p[1], heading]
            })
            .collect();
        let boxes: Vec<Value> = self
            .parked_car_m
            .iter()
            .map(|p| {
                json!({"id": "car", "type": "vehicle", "x": p[0], "y": p[1], "heading": 0.0, "length": 4.5,
                       "width": 2.0, "height": 1.6, "vx": 0.0, "vy": 0.0})
            })
            .collect();
        let frames: Vec<Value> = (0..11).map(|k| json!({"time_s": k as f64 * 0.5, "boxes": boxes})).collect();
        json!({
            "schema": "s2sim-scenario/1", "token": self.token, "log_id": self.log_id,
            "ego": {"x": 0.0, "y": 0.0, "heading": heading, "vx": v, "vy": 0.0, "ax": 0.0, "ay": 0.0},
            "ego_history_xyh_2hz": hist,
            "driving_command": self.command,
            "map": {"drivable_areas": [{"id": "road", "type": "roadblock", "polygon": road}],
                    "route_centerline": centerline, "speed_limit_mps": 15.0},
            "agents": {"frames": frames},
            "candidates": [{"name": "expert", "interval_length": 0.5, "poses": expert}],
            "reference": {"mode": "pdm_closed"}
        })
    }

    /// The scene, parsed and validated as a file would be.
    pub fn scenario(&self) -> Scenario {
        // The JSON above is built from finite numbers and fixed keys: it always parses (the doc test and every
        // caller's test exercise it).
        sim::format::parse_scenario(self.json().to_string().as_bytes()).expect("a training scene is valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_expert_turns_with_the_command() {
        for cmd in ["left", "straight", "right"] {
            let s = ArcScene::new("t", "l", 8.0, cmd).scenario();
            let last = s.candidates[0].trajectory.poses[7];
            // 32 m of arc (8 m/s for 4 s): straight along x, or on a circle of radius 1/0.03 m.
            let want_x = if cmd == "straight" { 32.0 } else { (0.03f64 * 32.0).sin() / 0.03 };
            assert!((last.x - want_x).abs() < 1e-9, "{cmd}: {last:?}");
            match cmd {
                "left" => assert!(last.y > 1.0, "{last:?}"),
                "right" => assert!(last.y < -1.0, "{last:?}"),
                _ => assert_eq!(last.y, 0.0),
            }
        }
    }

    #[test]
    fn a_parked_car_is_in_every_frame() {
        let mut a = ArcScene::new("t", "l", 5.0, "straight");
        a.parked_car_m = Some([12.0, 6.0]);
        let j = a.json();
        for f in j["agents"]["frames"].as_array().unwrap() {
            assert_eq!(f["boxes"][0]["x"], 12.0);
        }
    }
}
