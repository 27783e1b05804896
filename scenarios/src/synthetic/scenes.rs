//! The shipped scenes, one function each, in a local frame (the ego's road starts at the origin along +x unless
//! said otherwise). Distances are along the road from its start; lane offsets are to the left of the road's path.

use std::f64::consts::PI;

use sim::format::{RawArea, RawMap, RawRoadblock};
use sim::scenario::{AgentKind, DrivingCommand};

use super::geom::{self, rot, Path, Pose};
use super::motion::{
    idm_follow, Idm, Lateral, Longitudinal, Obstacle, SpeedProfile, EGO_CENTER_M, EGO_FRONT_M, EGO_HALF_WIDTH_M,
};
use super::{AgentMotion, AgentSpec, EgoSpec, Road, SceneSpec};

use AgentKind::{Barrier, Pedestrian, TrafficCone, Vehicle};

/// Box dimensions `[length, width, height]`.
const CAR: [f64; 3] = [4.7, 1.9, 1.55];
const SUV: [f64; 3] = [5.0, 2.0, 1.8];
const VAN: [f64; 3] = [5.4, 2.05, 2.2];
const TRUCK: [f64; 3] = [12.0, 2.55, 3.6];
const PED: [f64; 3] = [0.6, 0.65, 1.75];
const CONE: [f64; 3] = [0.35, 0.35, 0.7];
const BARRIER: [f64; 3] = [2.5, 0.45, 1.0];

const HIGHWAY: &str = "synthetic-highway-01";
const SUBURB: &str = "synthetic-suburb-02";
const URBAN: &str = "synthetic-urban-03";
const JUNCTION: &str = "synthetic-junction-04";

/// Every scene.
pub(crate) fn all() -> Vec<SceneSpec> {
    vec![
        highway_straight_free(),
        highway_gentle_curve(),
        highway_slower_lead(),
        highway_braking_lead(),
        highway_cut_in(),
        suburb_tight_corner(),
        suburb_oncoming_overtake(),
        suburb_carpark(),
        urban_stopped_car(),
        urban_crossing_pedestrian(),
        urban_cone_row(),
        intersection_straight(),
        intersection_left_turn(),
    ]
}

fn along(path: Path, s0: f64, long: SpeedProfile) -> AgentMotion {
    AgentMotion::OnPath { path, s0, long, lat: Lateral::fixed(0.0) }
}

fn fixed_on(path: &Path, s: f64, d: f64, dh: f64) -> AgentMotion {
    let p = path.pose(s);
    let q = p.point(0.0, d);
    AgentMotion::Fixed(Pose::new(q[0], q[1], p.h + dh))
}

fn lane_follow(ego: &EgoSpec, v_desired: f64, obstacles: &[Obstacle]) -> Vec<[f64; 3]> {
    let table = idm_follow(&Idm::new(v_desired), ego.s, ego.v, ego.a, obstacles);
    ego.follow(&table, &Lateral::fixed(0.0))
}

fn named(c: Vec<(&str, Vec<[f64; 3]>)>) -> Vec<(String, Vec<[f64; 3]>)> {
    c.into_iter().map(|(n, p)| (n.to_string(), p)).collect()
}

fn straight_road(len: f64, w: f64, fwd: usize, d0: f64, opp: usize, splits: &[f64], limit: Option<f64>) -> Road {
    Road {
        path: Path::new(0.0, 0.0, 0.0).line(len),
        w,
        fwd,
        d0,
        opp,
        splits: splits.to_vec(),
        limit,
        prefix: String::new(),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Highway log
// ---------------------------------------------------------------------------------------------------------------

fn highway_straight_free() -> SceneSpec {
    let w = 3.6;
    let road = straight_road(260.0, w, 3, w, 0, &[0.0, 90.0, 170.0, 260.0], Some(22.22));
    let ego = EgoSpec { path: road.fwd_lane_path(1), s: 50.0, v: 20.0, a: 0.3 };
    let lead = SpeedProfile::constant(21.0);
    let agents = vec![
        AgentSpec::new("car_left", Vehicle, CAR, along(road.fwd_lane_path(0), 75.0, SpeedProfile::constant(24.0))),
        AgentSpec::new(
            "car_right_behind",
            Vehicle,
            SUV,
            along(road.fwd_lane_path(2), 38.0, SpeedProfile::constant(19.0)),
        ),
        AgentSpec::new("truck_right", Vehicle, TRUCK, along(road.fwd_lane_path(2), 95.0, SpeedProfile::constant(18.0))),
        AgentSpec::new("lead_far", Vehicle, CAR, along(road.fwd_lane_path(1), 125.0, lead.clone())),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 22.22, &[Obstacle::on_path(125.0, CAR[0], lead)])),
        ("lane_change_left", ego.follow(&SpeedProfile::constant(20.0), &Lateral::fixed(0.0).then(0.3, 4.0, w))),
        ("aggressive", ego.follow(&SpeedProfile::constant(20.0).then(0.0, 3.5), &Lateral::fixed(0.0))),
    ]);
    SceneSpec {
        token: "highway_straight_free".into(),
        log_id: HIGHWAY.into(),
        category: "road_free".into(),
        description: "Straight 3-lane one-way road (w 3.6 m, limit 22.22 m/s), ego in the middle lane at 20 m/s; \
                      free-flowing traffic: a faster car ahead on the left, a truck ahead and an SUV behind on the \
                      right, a lead 75 m ahead at 21 m/s. Candidates: constant velocity, IDM lane following, a lane \
                      change to the left behind the faster car, and a 3.5 m/s² acceleration (comfort)."
            .into(),
        site: "highway_straight".into(),
        map: road.map(),
        ego,
        agents_dt: 0.5,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

fn highway_gentle_curve() -> SceneSpec {
    let w = 3.5;
    let path = Path::new(0.0, 0.0, 0.0).line(40.0).arc(300.0, 0.6).line(60.0);
    let road = Road {
        path,
        w,
        fwd: 2,
        d0: w / 2.0,
        opp: 0,
        splits: vec![0.0, 70.0, 150.0, 220.0, 280.0],
        limit: Some(22.22),
        prefix: String::new(),
    };
    let ego = EgoSpec { path: road.fwd_lane_path(1), s: 45.0, v: 18.0, a: 0.0 };
    let lead = SpeedProfile::constant(17.5);
    let agents = vec![
        AgentSpec::new("car_left", Vehicle, CAR, along(road.fwd_lane_path(0), 75.0, SpeedProfile::constant(20.0))),
        AgentSpec::new("lead", Vehicle, SUV, along(road.fwd_lane_path(1), 105.0, lead.clone())),
        AgentSpec::new("follower", Vehicle, CAR, along(road.fwd_lane_path(1), 10.0, SpeedProfile::constant(18.0))),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 22.22, &[Obstacle::on_path(105.0, SUV[0], lead)])),
        ("brake", ego.brake(3.0)),
        ("swerve_right", ego.follow(&SpeedProfile::constant(18.0), &Lateral::fixed(0.0).then(0.5, 2.5, -3.8))),
    ]);
    SceneSpec {
        token: "highway_gentle_curve".into(),
        log_id: HIGHWAY.into(),
        category: "road_free".into(),
        description: "Left curve of radius 300 m (0.6 rad) on a 2-lane one-way road, ego in the right lane at \
                      18 m/s just into the curve. Constant velocity runs straight off the outside of the curve \
                      (DAC 0); swerve_right leaves the road on the right (DAC 0); lane following keeps 17.5 m/s \
                      behind a lead 60 m ahead; brake at 3 m/s²."
            .into(),
        site: "highway_curve".into(),
        map: road.map(),
        ego,
        agents_dt: 0.1,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

fn highway_slower_lead() -> SceneSpec {
    let w = 3.5;
    let road = straight_road(240.0, w, 2, w / 2.0, 0, &[0.0, 80.0, 160.0, 240.0], Some(16.67));
    let ego = EgoSpec { path: road.fwd_lane_path(1), s: 45.0, v: 15.0, a: 0.0 };
    let lead = SpeedProfile::constant(8.0);
    let agents = vec![
        AgentSpec::new("slow_lead", Vehicle, VAN, along(road.fwd_lane_path(1), 75.0, lead.clone())),
        AgentSpec::new("car_left", Vehicle, CAR, along(road.fwd_lane_path(0), 87.0, SpeedProfile::constant(17.5))),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 16.67, &[Obstacle::on_path(75.0, VAN[0], lead)])),
        ("brake", ego.brake(2.5)),
        ("lane_change_left", ego.follow(&SpeedProfile::constant(15.0), &Lateral::fixed(0.0).then(0.0, 4.0, w))),
    ]);
    SceneSpec {
        token: "highway_slower_lead".into(),
        log_id: HIGHWAY.into(),
        category: "lead_vehicle".into(),
        description: "2-lane one-way road, ego in the right lane at 15 m/s closing on a van 30 m ahead at 8 m/s. \
                      Constant velocity rear-ends it (at fault, NC 0); lane following slows down behind it; \
                      lane_change_left overtakes behind a faster car on the left; brake at 2.5 m/s²."
            .into(),
        site: "highway_slower_lead".into(),
        map: road.map(),
        ego,
        agents_dt: 0.5,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

fn highway_braking_lead() -> SceneSpec {
    let w = 3.5;
    let road = straight_road(220.0, w, 2, w / 2.0, 0, &[0.0, 75.0, 150.0, 220.0], Some(13.89));
    let ego = EgoSpec { path: road.fwd_lane_path(1), s: 45.0, v: 13.0, a: 0.0 };
    let lead = SpeedProfile::constant(13.0).then(0.8, -5.0);
    let agents = vec![
        AgentSpec::new("braking_lead", Vehicle, CAR, along(road.fwd_lane_path(1), 70.0, lead.clone())),
        AgentSpec::new("car_alongside", Vehicle, SUV, along(road.fwd_lane_path(0), 44.0, SpeedProfile::constant(13.2))),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 13.89, &[Obstacle::on_path(70.0, CAR[0], lead)])),
        ("brake", ego.brake(4.0)),
        ("lane_change_left", ego.follow(&SpeedProfile::constant(13.0), &Lateral::fixed(0.0).then(0.2, 2.7, w))),
    ]);
    SceneSpec {
        token: "highway_braking_lead".into(),
        log_id: HIGHWAY.into(),
        category: "lead_vehicle".into(),
        description: "2-lane one-way road, ego at 13 m/s 25 m (centre to rear axle) behind a lead at the same speed \
                      that brakes at 5 m/s² to a stop from t = 0.8 s; an SUV drives alongside in the left lane. \
                      Constant velocity rear-ends the lead; lane following brakes behind it; lane_change_left \
                      sideswipes the SUV (at fault: ego in two lanes); brake at 4 m/s²."
            .into(),
        site: "highway_braking_lead".into(),
        map: road.map(),
        ego,
        agents_dt: 0.1,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

fn highway_cut_in() -> SceneSpec {
    let w = 3.6;
    let road = straight_road(250.0, w, 3, w, 0, &[0.0, 85.0, 170.0, 250.0], Some(19.44));
    let ego_path = road.fwd_lane_path(1);
    let ego = EgoSpec { path: ego_path.clone(), s: 45.0, v: 16.0, a: 0.0 };
    let cutter = SpeedProfile::constant(12.0);
    let lead = SpeedProfile::constant(15.0);
    let agents = vec![
        AgentSpec::new(
            "cutter",
            Vehicle,
            CAR,
            AgentMotion::OnPath {
                path: ego_path.clone(),
                s0: 63.0,
                long: cutter.clone(),
                lat: Lateral::fixed(w).then(0.3, 2.8, 0.0),
            },
        ),
        AgentSpec::new("car_right", Vehicle, SUV, along(road.fwd_lane_path(2), 49.0, SpeedProfile::constant(16.3))),
        AgentSpec::new("lead_far", Vehicle, CAR, along(ego_path, 125.0, lead.clone())),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        (
            "lane_follow",
            lane_follow(
                &ego,
                19.44,
                &[Obstacle::on_path(63.0, CAR[0], cutter), Obstacle::on_path(125.0, CAR[0], lead)],
            ),
        ),
        ("brake", ego.brake(3.5)),
        ("lane_change_right", ego.follow(&SpeedProfile::constant(16.0), &Lateral::fixed(0.0).then(0.3, 2.8, -w))),
    ]);
    SceneSpec {
        token: "highway_cut_in".into(),
        log_id: HIGHWAY.into(),
        category: "cut_in".into(),
        description: "3-lane one-way road, ego in the middle lane at 16 m/s; a car 18 m ahead in the left lane at \
                      12 m/s cuts into the ego lane from t = 0.3 s to 2.8 s, an SUV drives just ahead in the right \
                      lane. Constant velocity hits the cutting-in car; lane following (which anticipates the cut-in) \
                      brakes hard behind it; lane_change_right runs into the SUV; brake at 3.5 m/s²."
            .into(),
        site: "highway_cut_in".into(),
        map: road.map(),
        ego,
        agents_dt: 0.1,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Suburb log
// ---------------------------------------------------------------------------------------------------------------

fn suburb_tight_corner() -> SceneSpec {
    let w = 3.4;
    let radius = 18.0;
    let arc = radius * PI / 2.0;
    let path = Path::new(0.0, 0.0, 0.0).line(55.0).arc(radius, -PI / 2.0).line(100.0);
    let len = path.length();
    let road = Road {
        path,
        w,
        fwd: 1,
        d0: -w / 2.0,
        opp: 1,
        splits: vec![0.0, 55.0, 55.0 + arc, len],
        limit: Some(8.33),
        prefix: String::new(),
    };
    let ego = EgoSpec { path: road.fwd_lane_path(0), s: 43.0, v: 6.5, a: -0.2 };
    let agents = vec![
        AgentSpec::new(
            "oncoming",
            Vehicle,
            CAR,
            along(road.opp_lane_path(0), len - (55.0 + 6.0), SpeedProfile::constant(6.0)),
        ),
        AgentSpec::new(
            "parked_after_corner",
            Vehicle,
            SUV,
            fixed_on(&road.fwd_lane_path(0), 55.0 + arc + 45.0, -w / 2.0 - 1.3, 0.0),
        ),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 6.5, &[])),
        ("brake", ego.brake(2.5)),
        ("aggressive", ego.follow(&SpeedProfile::constant(6.5).then(0.0, 2.5), &Lateral::fixed(0.0))),
    ]);
    SceneSpec {
        token: "suburb_tight_corner".into(),
        log_id: SUBURB.into(),
        category: "road_free".into(),
        description: "Two-way road (one lane each way, w 3.4 m, limit 8.33 m/s) with a 90° right corner of radius \
                      18 m 12 m ahead; ego at 6.5 m/s; an oncoming car has just come out of the corner, a car is parked \
                      off the road after it. Constant velocity goes straight across the oncoming lane and off the road \
                      (DAC 0); lane following takes the corner at 6.5 m/s (lateral 2.6 m/s²); aggressive \
                      accelerates at 2.5 m/s² into the corner (comfort); brake at 2.5 m/s²."
            .into(),
        site: "suburb_corner".into(),
        map: road.map(),
        ego,
        agents_dt: 0.5,
        agents,
        command: DrivingCommand::Right,
        candidates,
    }
}

fn suburb_oncoming_overtake() -> SceneSpec {
    let w = 3.5;
    let len = 230.0;
    let road = straight_road(len, w, 1, -w / 2.0, 1, &[0.0, 80.0, 160.0, len], Some(13.89));
    let ego = EgoSpec { path: road.fwd_lane_path(0), s: 45.0, v: 12.0, a: 0.0 };
    let lead = SpeedProfile::constant(5.0);
    let agents = vec![
        AgentSpec::new("slow_lead", Vehicle, VAN, along(road.fwd_lane_path(0), 70.0, lead.clone())),
        AgentSpec::new(
            "oncoming",
            Vehicle,
            CAR,
            along(road.opp_lane_path(0), len - 130.0, SpeedProfile::constant(12.0)),
        ),
        AgentSpec::new(
            "oncoming_2",
            Vehicle,
            SUV,
            along(road.opp_lane_path(0), len - 195.0, SpeedProfile::constant(12.5)),
        ),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 13.89, &[Obstacle::on_path(70.0, VAN[0], lead)])),
        ("overtake", ego.follow(&SpeedProfile::constant(12.0), &Lateral::fixed(0.0).then(0.3, 2.3, w))),
        ("brake", ego.brake(3.0)),
    ]);
    SceneSpec {
        token: "suburb_oncoming_overtake".into(),
        log_id: SUBURB.into(),
        category: "oncoming".into(),
        description: "Straight two-way road, one lane each way (the opposite lane in its own off-route roadblocks), \
                      ego at 12 m/s behind a van at 5 m/s 25 m ahead, oncoming cars 85 m and 150 m ahead at \
                      12 m/s. overtake pulls into the oncoming lane and meets the first oncoming car head-on (NC 0, \
                      DDC); constant velocity rear-ends the van; lane following slows behind it; brake at 3 m/s²."
            .into(),
        site: "suburb_two_way".into(),
        map: road.map(),
        ego,
        agents_dt: 0.5,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

fn suburb_carpark() -> SceneSpec {
    let w = 3.5;
    let road = straight_road(200.0, w, 1, -w / 2.0, 1, &[0.0, 70.0, 140.0, 200.0], Some(11.11));
    let ego = EgoSpec { path: road.fwd_lane_path(0), s: 45.0, v: 5.5, a: 0.0 };
    // Car park on the right of the road from 50 m to 95 m, 30 m deep, overlapping the road edge by 0.3 m.
    let (cp0, cp1, edge) = (54.0, 99.0, -w);
    let carpark = vec![
        road.path.point(cp0, edge + 0.3),
        road.path.point(cp0, edge - 30.0),
        road.path.point(cp1, edge - 30.0),
        road.path.point(cp1, edge + 0.3),
    ];
    let mut agents = Vec::new();
    // Two rows of parked cars, nose in, deep inside the car park.
    for (row, d) in [edge - 14.0, edge - 24.0].into_iter().enumerate() {
        for k in 0..6 {
            if (row + k) % 3 == 2 {
                continue; // a few empty bays
            }
            let s = cp0 + 8.0 + 5.5 * k as f64;
            agents.push(AgentSpec::new(
                &format!("parked_{row}_{k}"),
                Vehicle,
                if k % 2 == 0 { CAR } else { SUV },
                fixed_on(&road.path, s, d, -PI / 2.0),
            ));
        }
    }
    let lead = SpeedProfile::constant(8.0);
    agents.push(AgentSpec::new("car_ahead", Vehicle, CAR, along(road.fwd_lane_path(0), 85.0, lead.clone())));
    agents.push(AgentSpec::new(
        "oncoming",
        Vehicle,
        CAR,
        along(road.opp_lane_path(0), 200.0 - 110.0, SpeedProfile::constant(9.0)),
    ));
    let slow = SpeedProfile::constant(5.5).then(0.0, -0.4);
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 11.11, &[Obstacle::on_path(85.0, CAR[0], lead)])),
        ("enter_carpark", ego.follow(&slow, &Lateral::fixed(0.0).then(1.8, 4.0, -5.0))),
        ("early_turn_off_road", ego.follow(&slow, &Lateral::fixed(0.0).then(0.0, 2.2, -5.0))),
    ]);
    SceneSpec {
        token: "suburb_carpark".into(),
        log_id: SUBURB.into(),
        category: "carpark".into(),
        description: "Two-way road, one lane each way, with a car park (45 m × 30 m, two rows of parked cars) on the \
                      right from 9 m ahead of the ego; ego at 5.5 m/s. enter_carpark turns right into the car park \
                      (drivable: DAC 1); early_turn_off_road turns right before the car park starts and crosses \
                      the verge (DAC 0); lane following and constant velocity stay on the road."
            .into(),
        site: "suburb_carpark".into(),
        map: RawMap { carparks: Some(vec![RawArea { id: "carpark0".into(), polygon: carpark }]), ..road.map() },
        ego,
        agents_dt: 0.5,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Urban log
// ---------------------------------------------------------------------------------------------------------------

fn urban_stopped_car() -> SceneSpec {
    let w = 3.3;
    let road = straight_road(200.0, w, 2, -w / 2.0, 1, &[0.0, 70.0, 140.0, 200.0], Some(13.89));
    let ego = EgoSpec { path: road.fwd_lane_path(1), s: 45.0, v: 10.0, a: 0.0 };
    let agents = vec![
        AgentSpec::new("stopped_car", Vehicle, CAR, along(road.fwd_lane_path(1), 85.0, SpeedProfile::constant(0.0))),
        AgentSpec::new(
            "car_left_ahead",
            Vehicle,
            CAR,
            along(road.fwd_lane_path(0), 105.0, SpeedProfile::constant(11.0)),
        ),
        AgentSpec::new(
            "oncoming",
            Vehicle,
            SUV,
            along(road.opp_lane_path(0), 200.0 - 140.0, SpeedProfile::constant(11.0)),
        ),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 13.89, &[Obstacle::standing(85.0 - CAR[0] / 2.0, 0.0, f64::INFINITY)])),
        ("lane_change_left", ego.follow(&SpeedProfile::constant(10.0), &Lateral::fixed(0.0).then(0.5, 3.0, w))),
        ("brake", ego.brake(3.0)),
    ]);
    SceneSpec {
        token: "urban_stopped_car".into(),
        log_id: URBAN.into(),
        category: "lead_vehicle".into(),
        description: "Urban road with two lanes in the ego's direction and one oncoming lane; ego in the right lane \
                      at 10 m/s, a car stopped in that lane 40 m ahead. Constant velocity hits it; lane following \
                      stops behind it; lane_change_left passes it in the free left lane; brake at 3 m/s²."
            .into(),
        site: "urban_stopped".into(),
        map: road.map(),
        ego,
        agents_dt: 0.5,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

fn urban_crossing_pedestrian() -> SceneSpec {
    let w = 3.4;
    let road = straight_road(200.0, w, 1, -w / 2.0, 1, &[0.0, 60.0, 130.0, 200.0], Some(11.11));
    let ego = EgoSpec { path: road.fwd_lane_path(0), s: 45.0, v: 9.0, a: 0.0 };
    let (s_cross, d_start, speed) = (75.0, -4.8, 1.2);
    let start = road.path.point(s_cross, d_start);
    let heading = road.path.pose(s_cross).h + PI / 2.0;
    // The pedestrian has left the ego lane (left edge at d = 0) once its back is past it.
    let t_clear = (0.0 - d_start + PED[0] / 2.0 + 0.3) / speed;
    let agents = vec![
        AgentSpec::new("pedestrian", Pedestrian, PED, AgentMotion::Walk { start, heading, speed }),
        AgentSpec::new("bystander", Pedestrian, PED, fixed_on(&road.path, 92.0, -5.2, PI / 2.0)),
        AgentSpec::new(
            "oncoming",
            Vehicle,
            CAR,
            along(road.opp_lane_path(0), 200.0 - 60.0, SpeedProfile::constant(9.0)),
        ),
        AgentSpec::new("parked", Vehicle, SUV, fixed_on(&road.path, 110.0, -w - 1.4, 0.0)),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 11.11, &[Obstacle::standing(s_cross - PED[1] / 2.0 - 0.5, 0.0, t_clear)])),
        ("brake", ego.brake(3.5)),
        ("swerve_left", ego.follow(&SpeedProfile::constant(9.0), &Lateral::fixed(0.0).then(0.0, 3.4, w - 0.3))),
    ]);
    SceneSpec {
        token: "urban_crossing_pedestrian".into(),
        log_id: URBAN.into(),
        category: "pedestrian".into(),
        description: "Two-way urban road, one lane each way; ego at 9 m/s; a pedestrian steps off the right kerb 30 m \
                      ahead and crosses at 1.2 m/s, in the ego's path from about 1.2 s to 3.6 s. Constant velocity \
                      hits the pedestrian (NC 0); lane following yields and stops before the crossing; brake at \
                      3.5 m/s²; swerve_left passes behind the pedestrian through the oncoming lane (DDC)."
            .into(),
        site: "urban_crossing".into(),
        map: road.map(),
        ego,
        agents_dt: 0.1,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

fn urban_cone_row() -> SceneSpec {
    let w = 3.5;
    let road = straight_road(200.0, w, 2, w / 2.0, 0, &[0.0, 70.0, 140.0, 200.0], Some(13.89));
    let ego = EgoSpec { path: road.fwd_lane_path(1), s: 45.0, v: 11.0, a: 0.0 };
    // A taper of cones closing the right lane, then a barrier across it.
    let taper = [-3.2, -2.7, -2.2, -1.7, -1.2, -0.7, -0.7, -0.7];
    let mut agents: Vec<AgentSpec> = taper
        .iter()
        .enumerate()
        .map(|(k, &d)| {
            AgentSpec::new(&format!("cone_{k}"), TrafficCone, CONE, fixed_on(&road.path, 79.0 + 3.0 * k as f64, d, 0.0))
        })
        .collect();
    agents.push(AgentSpec::new("barrier", Barrier, BARRIER, fixed_on(&road.path, 104.0, -w / 2.0, PI / 2.0)));
    agents.push(AgentSpec::new(
        "car_left",
        Vehicle,
        CAR,
        along(road.fwd_lane_path(0), 80.0, SpeedProfile::constant(12.0)),
    ));
    // The first cone inside the ego's swept width.
    let first = taper
        .iter()
        .enumerate()
        .find(|(_, &d)| (d - -w / 2.0).abs() < EGO_HALF_WIDTH_M + CONE[1] / 2.0)
        .map(|(k, _)| 79.0 + 3.0 * k as f64)
        .expect("a cone in the lane");
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 13.89, &[Obstacle::standing(first - CONE[0] / 2.0, 0.0, f64::INFINITY)])),
        ("lane_change_left", ego.follow(&SpeedProfile::constant(11.0), &Lateral::fixed(0.0).then(0.0, 4.0, w))),
        ("brake", ego.brake(3.0)),
    ]);
    SceneSpec {
        token: "urban_cone_row".into(),
        log_id: URBAN.into(),
        category: "static_object".into(),
        description: "2-lane one-way road; the right (ego) lane is closed by a taper of 8 traffic cones from 34 m \
                      ahead and a barrier; ego at 11 m/s. Constant velocity drives into the cones (static object: \
                      NC 0.5); lane following stops before the first cone in its path; lane_change_left merges \
                      into the free left lane behind a car; brake at 3 m/s²."
            .into(),
        site: "urban_cones".into(),
        map: road.map(),
        ego,
        agents_dt: 0.5,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Junction log: one 4-arm intersection, two scenes
// ---------------------------------------------------------------------------------------------------------------

/// A 4-arm intersection centred at the origin: arms W, S, E, N (inbound headings 0, π/2, π, 3π/2), `n` lanes per
/// direction (lane 0 next to the centre line), a square box of half-size `h`, inbound arms `l_in` long and
/// outbound ones `l_out`. Every inbound lane goes straight, lane 0 also turns left, lane n−1 also turns right;
/// each movement is a roadblock connector.
struct Junction {
    n: usize,
    w: f64,
    h: f64,
    l_in: f64,
    l_out: f64,
    limit: Option<f64>,
}

const ARMS: [&str; 4] = ["W", "S", "E", "N"];

#[derive(Clone, Copy, PartialEq)]
enum Turn {
    Straight,
    Left,
    Right,
}

impl Junction {
    fn theta(k: usize) -> f64 {
        k as f64 * PI / 2.0
    }

    fn lane_d(&self, i: usize) -> f64 {
        -(i as f64 + 0.5) * self.w
    }

    fn in_path(&self, k: usize) -> Path {
        let p = rot(Self::theta(k), [-self.h - self.l_in, 0.0]);
        Path::new(p[0], p[1], Self::theta(k)).line(self.l_in)
    }

    fn out_path(&self, k: usize) -> Path {
        let p = rot(Self::theta(k), [-self.h, 0.0]);
        Path::new(p[0], p[1], Self::theta(k) + PI).line(self.l_out)
    }

    /// The movement's connector path, from the box edge, on the lane's centre (straight: on the road centre line).
    fn connector_path(&self, k: usize, turn: Turn) -> Path {
        let th = Self::theta(k);
        let n = self.n as f64;
        match turn {
            Turn::Straight => {
                let p = rot(th, [-self.h, 0.0]);
                Path::new(p[0], p[1], th).line(2.0 * self.h)
            }
            Turn::Left => {
                let p = rot(th, [-self.h, -0.5 * self.w]);
                Path::new(p[0], p[1], th).arc(self.h + 0.5 * self.w, PI / 2.0)
            }
            Turn::Right => {
                let p = rot(th, [-self.h, -(n - 0.5) * self.w]);
                Path::new(p[0], p[1], th).arc(self.h - (n - 0.5) * self.w, -PI / 2.0)
            }
        }
    }

    /// The arm a movement from arm `k` leaves by.
    fn exit_arm(k: usize, turn: Turn) -> usize {
        match turn {
            Turn::Straight => (k + 2) % 4,
            Turn::Left => (k + 3) % 4,
            Turn::Right => (k + 1) % 4,
        }
    }

    /// A vehicle's path from the start of arm `k`'s inbound lane `i` through the movement to the end of the exit arm.
    fn route_path(&self, k: usize, i: usize, turn: Turn) -> Path {
        let th = Self::theta(k);
        let n = self.n as f64;
        let d = match turn {
            Turn::Straight => self.lane_d(i),
            Turn::Left => -0.5 * self.w,
            Turn::Right => -(n - 0.5) * self.w,
        };
        let p = rot(th, [-self.h - self.l_in, d]);
        let path = Path::new(p[0], p[1], th).line(self.l_in);
        match turn {
            Turn::Straight => path.line(2.0 * self.h + self.l_out),
            Turn::Left => path.arc(self.h + 0.5 * self.w, PI / 2.0).line(self.l_out),
            Turn::Right => path.arc(self.h - (n - 0.5) * self.w, -PI / 2.0).line(self.l_out),
        }
    }

    fn map(&self, route: Vec<String>) -> RawMap {
        let (w, n) = (self.w, self.n);
        let mut blocks: Vec<RawRoadblock> = Vec::new();
        let band = |i: usize| -(i as f64 + 1.0) * w;
        for k in [0, 2, 1, 3] {
            let a = ARMS[k];
            let out = self.out_path(k);
            let lanes = (0..n)
                .map(|i| {
                    geom::lane(&format!("out{a}{i}"), &out, 0.0, self.l_out, self.lane_d(i), w, self.limit, vec![])
                })
                .collect();
            blocks.push(geom::roadblock(&format!("out{a}"), false, &out, 0.0, self.l_out, band(n - 1), 0.0, lanes));
            let inp = self.in_path(k);
            let lanes = (0..n)
                .map(|i| {
                    let mut next = vec![format!("c{a}{}{i}", ARMS[Self::exit_arm(k, Turn::Straight)])];
                    if i == 0 {
                        next.push(format!("c{a}{}{i}", ARMS[Self::exit_arm(k, Turn::Left)]));
                    }
                    if i == n - 1 {
                        next.push(format!("c{a}{}{i}", ARMS[Self::exit_arm(k, Turn::Right)]));
                    }
                    geom::lane(&format!("in{a}{i}"), &inp, 0.0, self.l_in, self.lane_d(i), w, self.limit, next)
                })
                .collect();
            blocks.push(geom::roadblock(&format!("in{a}"), false, &inp, 0.0, self.l_in, band(n - 1), 0.0, lanes));
        }
        for k in [0, 2, 1, 3] {
            let a = ARMS[k];
            for turn in [Turn::Straight, Turn::Right, Turn::Left] {
                let b = ARMS[Self::exit_arm(k, turn)];
                let path = self.connector_path(k, turn);
                let len = path.length();
                let id = format!("x{a}{b}");
                let block = match turn {
                    Turn::Straight => {
                        let lanes = (0..n)
                            .map(|i| {
                                geom::lane(
                                    &format!("c{a}{b}{i}"),
                                    &path,
                                    0.0,
                                    len,
                                    self.lane_d(i),
                                    w,
                                    self.limit,
                                    vec![format!("out{b}{i}")],
                                )
                            })
                            .collect();
                        geom::roadblock(&id, true, &path, 0.0, len, band(n - 1), 0.0, lanes)
                    }
                    _ => {
                        let i = if turn == Turn::Left { 0 } else { n - 1 };
                        let lane = geom::lane(
                            &format!("c{a}{b}{i}"),
                            &path,
                            0.0,
                            len,
                            0.0,
                            w,
                            self.limit,
                            vec![format!("out{b}{i}")],
                        );
                        geom::roadblock(&id, true, &path, 0.0, len, -w / 2.0, w / 2.0, vec![lane])
                    }
                };
                blocks.push(block);
            }
        }
        let h = self.h;
        RawMap {
            roadblocks: Some(blocks),
            intersections: Some(vec![RawArea {
                id: "isec0".into(),
                polygon: vec![[-h, -h], [h, -h], [h, h], [-h, h]],
            }]),
            carparks: Some(Vec::new()),
            route_roadblock_ids: Some(route),
            ..RawMap::default()
        }
    }
}

const JUNCTION_GEOMETRY: Junction = Junction { n: 2, w: 3.5, h: 11.5, l_in: 80.0, l_out: 90.0, limit: Some(11.11) };

/// The first arc length of `path` (scanning at 1 cm) where `pred` holds for the point there.
fn first_s(path: &Path, pred: impl Fn([f64; 2]) -> bool) -> f64 {
    let n = (path.length() * 100.0) as usize;
    (0..=n).map(|i| i as f64 / 100.0).find(|&s| pred(path.point(s, 0.0))).expect("the path reaches the region")
}

fn intersection_straight() -> SceneSpec {
    let j = JUNCTION_GEOMETRY;
    let ego = EgoSpec { path: j.route_path(0, 1, Turn::Straight), s: 45.0, v: 8.0, a: 0.3 };
    let aggressive = SpeedProfile::constant(8.0).then(0.0, 3.5);
    // Cross traffic N → S in lane 1 (x = −1.5 w), timed so that its centre is on the ego lane's centre line when
    // the aggressive candidate's front reaches its near side.
    let x_cross = j.lane_d(1); // N→S lane 1 lies at x = −1.5 w (its right is −x)
    let ego_x0 = ego.pose().x;
    let t_hit = (0..=4000)
        .map(|i| i as f64 / 1000.0)
        .find(|&t| ego_x0 + EGO_FRONT_M + aggressive.sv(t).0 >= x_cross - CAR[1] / 2.0)
        .expect("reaches");
    let v_cross = 9.0;
    let cross_path = j.route_path(3, 1, Turn::Straight);
    let y_ego_lane = j.lane_d(1);
    // Arc length on the N→S path is (h + l_in) − y.
    let s_cross0 = (j.h + j.l_in) - y_ego_lane - v_cross * t_hit;
    let waiting_path = j.in_path(1).offset(j.lane_d(0));
    let agents = vec![
        AgentSpec::new("cross", Vehicle, SUV, along(cross_path, s_cross0, SpeedProfile::constant(v_cross))),
        AgentSpec::new("waiting_south", Vehicle, CAR, fixed_on(&waiting_path, j.l_in - 3.5, 0.0, 0.0)),
        AgentSpec::new(
            "oncoming",
            Vehicle,
            CAR,
            along(j.route_path(2, 0, Turn::Straight), j.l_in - 25.0, SpeedProfile::constant(8.0)),
        ),
        AgentSpec::new(
            "follower",
            Vehicle,
            CAR,
            along(j.route_path(0, 0, Turn::Straight), 25.0, SpeedProfile::constant(8.0)),
        ),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, 11.11, &[])),
        ("brake", ego.brake(2.0)),
        ("aggressive", ego.follow(&aggressive, &Lateral::fixed(0.0))),
    ]);
    SceneSpec {
        token: "intersection_straight".into(),
        log_id: JUNCTION.into(),
        category: "intersection".into(),
        description: format!(
            "4-arm intersection, 2 lanes per direction (w 3.5 m), box half-size 11.5 m, lane connectors in roadblock \
             connectors; ego in the right lane of arm W, 35 m before the box at 8 m/s, route straight W→E. A car \
             crosses N→S at 9 m/s through the box around t = {t_hit:.1} s, one waits at the S stop line, one \
             comes the other way. Lane following and constant velocity reach the box after the crossing car has \
             gone; aggressive (3.5 m/s²) hits it; brake at 2 m/s²."
        ),
        site: "junction".into(),
        map: j.map(vec!["inW".into(), "xWE".into(), "outE".into()]),
        ego,
        agents_dt: 0.1,
        agents,
        command: DrivingCommand::Straight,
        candidates,
    }
}

fn intersection_left_turn() -> SceneSpec {
    let j = JUNCTION_GEOMETRY;
    let w = j.w;
    let path = j.route_path(0, 0, Turn::Left);
    let ego = EgoSpec { path: path.clone(), s: j.l_in - 12.0, v: 6.0, a: -0.3 };
    let turn_speed = 6.0;
    // Oncoming E → W in lane 0 (y = +w/2): its centre is where the ego's path crosses that lane's centre line when
    // the ego's centre gets there at constant speed.
    let s_conf = first_s(&path, |p| p[1] >= w / 2.0);
    let x_conf = path.point(s_conf, 0.0)[0];
    let t_conf = (s_conf - EGO_CENTER_M - ego.s) / turn_speed;
    let v_onc = 10.0;
    let onc_path = j.route_path(2, 0, Turn::Straight);
    // Arc length on the E→W path is (h + l_in) − x.
    let s_onc0 = (j.h + j.l_in) - x_conf - v_onc * t_conf;
    // Yield: stop before the ego's path enters the oncoming lanes (y ≥ 0), until the oncoming car's rear is past
    // the westmost point of the ego's swept path inside them.
    let s_enter = first_s(&path, |p| p[1] >= -0.2);
    let x_west = (0..=2000)
        .map(|i| path.point(s_enter + i as f64 * 0.01, 0.0))
        .filter(|p| p[1] <= w + 1.0)
        .map(|p| p[0])
        .fold(f64::INFINITY, f64::min)
        - 2.0;
    let t_clear = ((j.h + j.l_in) - (x_west - CAR[0] / 2.0) - s_onc0) / v_onc;
    let agents = vec![
        AgentSpec::new("oncoming", Vehicle, CAR, along(onc_path, s_onc0, SpeedProfile::constant(v_onc))),
        AgentSpec::new(
            "waiting_north",
            Vehicle,
            SUV,
            fixed_on(&j.in_path(3).offset(j.lane_d(0)), j.l_in - 3.5, 0.0, 0.0),
        ),
        AgentSpec::new(
            "car_right_lane",
            Vehicle,
            CAR,
            along(j.route_path(0, 1, Turn::Straight), j.l_in - 20.0, SpeedProfile::constant(7.0)),
        ),
    ];
    let candidates = named(vec![
        ("constant_velocity", ego.constant_velocity()),
        ("lane_follow", lane_follow(&ego, turn_speed, &[Obstacle::standing(s_enter - 1.0, 0.0, t_clear)])),
        ("turn_no_yield", ego.follow(&SpeedProfile::constant(turn_speed), &Lateral::fixed(0.0))),
        ("brake", ego.brake(2.5)),
    ]);
    SceneSpec {
        token: "intersection_left_turn".into(),
        log_id: JUNCTION.into(),
        category: "intersection".into(),
        description: format!(
            "The same 4-arm intersection; ego in the left lane of arm W, 12 m before the box at 6 m/s, route left \
             W→N through the left-turn connector (radius 13.25 m). An oncoming car goes straight E→W at 10 m/s and \
             reaches the ego's turning path around t = {t_conf:.1} s. turn_no_yield turns at constant speed into it \
             (NC 0); lane following slows and waits before the oncoming lanes until the car has passed \
             (t = {t_clear:.1} s); constant velocity goes straight on; brake at 2.5 m/s²."
        ),
        site: "junction".into(),
        map: j.map(vec!["inW".into(), "xWN".into(), "outN".into()]),
        ego,
        agents_dt: 0.5,
        agents,
        command: DrivingCommand::Left,
        candidates,
    }
}
