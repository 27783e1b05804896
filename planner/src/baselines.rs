//! The baseline planners (the registry that names them is [`crate::registry`]).
//!
//! | name | planner | access |
//! |---|---|---|
//! | `constant-velocity` | [`ConstantVelocity`]: NAVSIM's `ConstantVelocityAgent` | agent input |
//! | `log-replay` | [`LogReplay`]: the scene's `expert` candidate (the recorded future) | whole scene |
//! | `pdm-closed` | [`PdmClosedPlanner`]: [`crate::pdm_closed`] resampled to 8 poses | scene + preparation |

use sim::scenario::Trajectory;
use sim::Pose2;

use crate::interface::{to_ego_frame, Access, PlanError, Planner, PlannerInput, INTERVAL_LENGTH_S, NUM_POSES};

/// NAVSIM's `ConstantVelocityAgent` (`navsim/agents/constant_velocity_agent.py`): straight ahead at the current
/// speed, poses `((k+1)·0.5·|v|, 0, 0)` for k = 0 … 7.
///
/// As in NAVSIM, where `EgoStatus.ego_velocity` is float32 and the poses array is built as float32: |v| is
/// `sqrt(vx² + vy²)` in float32 arithmetic on the float32 body-frame velocity, each x is rounded to float32
/// (`(k+1)·0.5` is exact, so the product rounds once whichever numpy casting rule applies), then widened to f64.
#[derive(Clone, Copy, Debug, Default)]
pub struct ConstantVelocity;

impl ConstantVelocity {
    /// The speed NAVSIM's agent computes, float32.
    pub fn speed_f32(vx: f64, vy: f64) -> f32 {
        let (vx, vy) = (vx as f32, vy as f32);
        (vx * vx + vy * vy).sqrt()
    }
}

impl Planner for ConstantVelocity {
    fn name(&self) -> &str {
        "constant-velocity"
    }

    fn plan(&self, input: &PlannerInput) -> Result<Trajectory, PlanError> {
        let ego = input.ego();
        let speed = Self::speed_f32(ego.vx_mps, ego.vy_mps);
        let poses = (0..NUM_POSES)
            .map(|k| {
                let x = (k as f32 + 1.0) * INTERVAL_LENGTH_S as f32 * speed;
                Pose2::new(x as f64, 0.0, 0.0)
            })
            .collect();
        Ok(Trajectory { interval_length_s: INTERVAL_LENGTH_S, poses })
    }
}

/// Name of the candidate [`LogReplay`] replays.
pub const EXPERT_CANDIDATE: &str = "expert";

/// Log replay of the expert: the scene's candidate named `expert` (the recorded future rear-axle poses, which
/// scenes converted from real logs carry), returned unchanged. Privileged (the future is ground truth), like
/// NAVSIM's `HumanAgent`. A scene without such a candidate is an error naming the candidates it has.
#[derive(Clone, Copy, Debug, Default)]
pub struct LogReplay;

impl Planner for LogReplay {
    fn name(&self) -> &str {
        "log-replay"
    }

    fn access(&self) -> Access {
        Access::Scene
    }

    fn plan(&self, input: &PlannerInput) -> Result<Trajectory, PlanError> {
        let scenario = input
            .privileged()
            .map(|p| p.scenario)
            .ok_or_else(|| PlanError::MissingAccess { planner: self.name().into(), what: "the whole scene" })?;
        match scenario.candidates.iter().find(|c| c.name == EXPERT_CANDIDATE) {
            Some(c) => Ok(c.trajectory.clone()),
            None => {
                let names: Vec<&str> = scenario.candidates.iter().map(|c| c.name.as_str()).collect();
                let available = if names.is_empty() { "no candidates".to_string() } else { names.join(", ") };
                Err(PlanError::NoExpert { available })
            }
        }
    }
}

/// PDM-Closed as a planner: [`crate::pdm_closed`] on the prepared scene (the same run NAVSIM's metric caching makes
/// for the EP reference), its 51 world-frame rear-axle poses at 10 Hz resampled to the 8 at t = 0.5, 1.0 … 4.0 s
/// (indices 5, 10 … 40: on the grid, so no interpolation) and expressed in the frame of the scene's ego rear axle
/// at t = 0 ([`to_ego_frame`]).
///
/// Privileged: it reads the corrected route and centerline from the [`sim::prepare::PreparedScene`], as in NAVSIM,
/// where PDM-Closed is built in metric caching rather than from an `AgentInput`.
///
/// Scoring this output is not quite what NAVSIM does with PDM-Closed's trajectory as the EP reference: the
/// reference is interpolated from all 51 poses with state 0 at the *projected* rear axle (zero velocity), whereas
/// 8 poses are interpolated from the real ego state at t = 0 with straight segments between the 0.5 s samples.
/// Scores of the two agree closely but not bit for bit.
#[derive(Clone, Copy, Debug, Default)]
pub struct PdmClosedPlanner;

/// Step of PDM-Closed's output between two output poses (0.5 s / 0.1 s).
const PDM_STEPS_PER_POSE: usize = 5;

impl PdmClosedPlanner {
    /// PDM-Closed's 10 Hz world-frame trajectory → 8 poses at 0.5 s in the ego frame at t = 0.
    pub fn resample(ego_rear_axle: &Pose2, trajectory_10hz: &[Pose2]) -> Result<Trajectory, PlanError> {
        let needed = NUM_POSES * PDM_STEPS_PER_POSE + 1;
        if trajectory_10hz.len() < needed {
            return Err(PlanError::Other(format!(
                "PDM-Closed returned {} states, need at least {needed}",
                trajectory_10hz.len()
            )));
        }
        let poses =
            (1..=NUM_POSES).map(|k| to_ego_frame(ego_rear_axle, &trajectory_10hz[k * PDM_STEPS_PER_POSE])).collect();
        Ok(Trajectory { interval_length_s: INTERVAL_LENGTH_S, poses })
    }
}

impl Planner for PdmClosedPlanner {
    fn name(&self) -> &str {
        "pdm-closed"
    }

    fn access(&self) -> Access {
        Access::PreparedScene
    }

    fn plan(&self, input: &PlannerInput) -> Result<Trajectory, PlanError> {
        let missing = || PlanError::MissingAccess { planner: "pdm-closed".into(), what: "the prepared scene" };
        let p = input.privileged().ok_or_else(missing)?;
        let prepared = p.prepared.ok_or_else(missing)?;
        let out = crate::pdm_closed::pdm_closed(p.scenario, prepared)?;
        Self::resample(&input.ego().rear_axle, &out.trajectory_10hz)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::interface::{plan_scenario, plan_scenarios, PlannerInput};
    use crate::registry::{planner_by_name, PLANNER_NAMES};
    use sim::format::parse_scenario;
    use sim::prepare::prepare;
    use sim::Scenario;

    /// A straight 2-lane-wide road along +x (simple map form), ego at the origin heading `heading` (the road is
    /// rotated with it), a lead car 30 m ahead at 5 m/s, 11 frames at 0.5 s; candidates `expert` and `other`.
    fn scene(vx: f64, vy: f64, heading: f64) -> Scenario {
        let (s, c) = heading.sin_cos();
        let w = |x: f64, y: f64| [x * c - y * s, x * s + y * c];
        let road: Vec<[f64; 2]> =
            [[-50.0, -4.0], [200.0, -4.0], [200.0, 4.0], [-50.0, 4.0]].iter().map(|p| w(p[0], p[1])).collect();
        let centerline: Vec<[f64; 2]> = [[-50.0, 0.0], [200.0, 0.0]].iter().map(|p| w(p[0], p[1])).collect();
        let frames: Vec<serde_json::Value> = (0..11)
            .map(|k| {
                let t = k as f64 * 0.5;
                let p = w(30.0 + 5.0 * t, 0.0);
                serde_json::json!({"time_s": t, "boxes": [{"id": "lead", "type": "vehicle", "x": p[0], "y": p[1],
                    "heading": heading, "length": 4.5, "width": 1.9, "height": 1.5, "vx": 5.0 * c, "vy": 5.0 * s}]})
            })
            .collect();
        let expert: Vec<[f64; 3]> =
            (1..=8).map(|k| [k as f64 * 0.5 * 7.0 + 0.01 * k as f64, 0.02 * k as f64, 0.001 * k as f64]).collect();
        let other: Vec<[f64; 3]> = (1..=8).map(|k| [k as f64, 0.0, 0.0]).collect();
        let j = serde_json::json!({
            "schema": "s2sim-scenario/1", "token": "straight",
            "ego": {"x": 0.0, "y": 0.0, "heading": heading, "vx": vx, "vy": vy, "ax": 0.0, "ay": 0.0},
            "ego_history_xyh_2hz": [[w(-1.5 * vx, 0.0)[0], w(-1.5 * vx, 0.0)[1], heading], [w(-vx, 0.0)[0], w(-vx, 0.0)[1], heading],
                                    [w(-0.5 * vx, 0.0)[0], w(-0.5 * vx, 0.0)[1], heading], [0.0, 0.0, heading]],
            "driving_command": "straight",
            "map": {"drivable_areas": [{"id": "road", "type": "roadblock", "polygon": road}],
                    "route_centerline": centerline, "speed_limit_mps": 12.0},
            "agents": {"frames": frames},
            "candidates": [{"name": "other", "interval_length": 0.5, "poses": other},
                           {"name": "expert", "interval_length": 0.5, "poses": expert}],
            "reference": {"mode": "pdm_closed"}
        });
        parse_scenario(j.to_string().as_bytes()).expect("valid scene")
    }

    #[test]
    fn constant_velocity_on_a_straight_line_is_exact() {
        let s = scene(10.0, 0.0, 0.0);
        let t = plan_scenario(&ConstantVelocity, &s, None).unwrap();
        assert_eq!(t.interval_length_s, 0.5);
        assert_eq!(t.poses.len(), 8);
        for (k, p) in t.poses.iter().enumerate() {
            assert_eq!((p.x, p.y, p.heading), ((k + 1) as f64 * 0.5 * 10.0, 0.0, 0.0));
        }
        // The heading of the world frame does not matter: the output is in the ego frame.
        let r = plan_scenario(&ConstantVelocity, &scene(10.0, 0.0, 2.0), None).unwrap();
        assert_eq!(r, t);
    }

    #[test]
    fn constant_velocity_uses_float32_like_navsim() {
        // |v| = hypot(vx, vy) of the body-frame velocity, in float32.
        let (vx, vy) = (7.3, 0.4);
        let s = scene(vx, vy, 0.3);
        let t = plan_scenario(&ConstantVelocity, &s, None).unwrap();
        let v32 = ((vx as f32) * (vx as f32) + (vy as f32) * (vy as f32)).sqrt();
        for (k, p) in t.poses.iter().enumerate() {
            let want = ((k as f32 + 1.0) * 0.5 * v32) as f64;
            assert_eq!(p.x, want);
            assert_eq!(p.x as f32 as f64, p.x, "x is a float32 value");
            assert_eq!((p.y, p.heading), (0.0, 0.0));
        }
        // Differs from the f64 computation in the last bits, as NAVSIM's does.
        let f64_x = 4.0 * vx.hypot(vy);
        assert!((t.poses[7].x - f64_x).abs() < 1e-5);
    }

    #[test]
    fn constant_velocity_sees_only_the_agent_input() {
        struct Probe;
        impl Planner for Probe {
            fn name(&self) -> &str {
                "probe"
            }
            fn plan(&self, input: &PlannerInput) -> Result<Trajectory, PlanError> {
                assert!(input.privileged().is_none());
                assert!(input.cameras().is_none());
                assert_eq!(input.agents().len(), 1);
                assert_eq!(input.agents()[0].x, 30.0, "frame 0 only");
                assert_eq!(input.ego_history().len(), 4);
                let local = input.ego_history_local();
                assert!((local[0].x + 15.0).abs() < 1e-12 && local[0].y.abs() < 1e-12);
                assert_eq!(local[3], Pose2::new(0.0, 0.0, 0.0));
                ConstantVelocity.plan(input)
            }
        }
        plan_scenario(&Probe, &scene(10.0, 0.0, 0.0), None).unwrap();
    }

    #[test]
    fn log_replay_reproduces_the_expert() {
        let s = scene(7.0, 0.0, 0.7);
        let t = plan_scenario(&LogReplay, &s, None).unwrap();
        assert_eq!(t, s.candidates.iter().find(|c| c.name == "expert").unwrap().trajectory);
        let mut none = s.clone();
        none.candidates.retain(|c| c.name != "expert");
        let e = plan_scenario(&LogReplay, &none, None).unwrap_err();
        assert_eq!(e, PlanError::NoExpert { available: "other".into() });
        assert!(e.to_string().contains("no candidate named `expert`"), "{e}");
        // Without the privileged access it cannot run.
        let e = LogReplay.plan(&PlannerInput::agent_view(&s)).unwrap_err();
        assert!(matches!(e, PlanError::MissingAccess { .. }), "{e}");
    }

    #[test]
    fn pdm_closed_planner_matches_its_trajectory_at_the_half_second_samples() {
        for heading in [0.0, 1.2, -2.5] {
            let s = scene(9.0, 0.0, heading);
            let prepared = prepare(&s).unwrap();
            let reference = crate::pdm_closed(&s, &prepared).unwrap();
            let t = plan_scenario(&PdmClosedPlanner, &s, Some(&prepared)).unwrap();
            assert_eq!(t.poses.len(), 8);
            for (k, p) in t.poses.iter().enumerate() {
                let world = s.ego.rear_axle.compose(p);
                let r = reference.trajectory_10hz[5 * (k + 1)];
                assert!((world.x - r.x).abs() < 1e-9 && (world.y - r.y).abs() < 1e-9, "{k}: {world:?} vs {r:?}");
                assert!(sim::angle::normalize_angle(world.heading - r.heading).abs() < 1e-12);
            }
            // It drives forward, behind the lead car.
            assert!(t.poses[7].x > 10.0 && t.poses[7].x < 40.0, "{:?}", t.poses[7]);
            // Preparing inside gives the same.
            assert_eq!(plan_scenario(&PdmClosedPlanner, &s, None).unwrap(), t);
        }
    }

    #[test]
    fn pdm_closed_reads_only_the_current_frame() {
        let s = scene(9.0, 0.0, 0.4);
        let mut blind = s.clone();
        for f in blind.agents.frames.iter_mut().skip(1) {
            f.clear();
        }
        assert_eq!(
            plan_scenario(&PdmClosedPlanner, &s, None).unwrap(),
            plan_scenario(&PdmClosedPlanner, &blind, None).unwrap()
        );
    }

    #[test]
    fn batch_form_equals_one_call_per_scene() {
        let a = scene(10.0, 0.0, 0.0);
        let mut b = scene(4.0, 1.0, 1.0);
        b.candidates.clear();
        for name in PLANNER_NAMES {
            let p = planner_by_name(name).unwrap();
            let batch = plan_scenarios(p.as_ref(), &[&a, &b], None);
            let single = vec![plan_scenario(p.as_ref(), &a, None), plan_scenario(p.as_ref(), &b, None)];
            assert_eq!(batch, single, "{name}");
        }
    }

    #[test]
    fn invalid_output_is_reported() {
        struct Bad;
        impl Planner for Bad {
            fn name(&self) -> &str {
                "bad"
            }
            fn plan(&self, _: &PlannerInput) -> Result<Trajectory, PlanError> {
                Ok(Trajectory { interval_length_s: 0.5, poses: vec![Pose2::new(f64::NAN, 0.0, 0.0); 8] })
            }
        }
        let e = plan_scenario(&Bad, &scene(1.0, 0.0, 0.0), None).unwrap_err();
        assert!(e.to_string().contains("planner `bad` returned an invalid trajectory: poses[0]"), "{e}");
    }

    #[test]
    fn to_ego_frame_inverts_compose() {
        let o = Pose2::new(3.0, -2.0, 2.9);
        let p = Pose2::new(1.5, 0.25, 0.5);
        let back = to_ego_frame(&o, &o.compose(&p));
        assert!(
            (back.x - p.x).abs() < 1e-12 && (back.y - p.y).abs() < 1e-12 && (back.heading - p.heading).abs() < 1e-12
        );
    }
}
