//! Motion of agents and of the ego's candidate trajectories: speed profiles, lateral manoeuvres, an IDM follower.

use super::geom::{Path, Pose};

/// Rear axle to front bumper of the ego (nuPlan Pacifica).
pub const EGO_FRONT_M: f64 = sim::VehicleParameters::PACIFICA.front_length;
/// Rear axle to rear bumper of the ego.
pub const EGO_REAR_M: f64 = sim::VehicleParameters::PACIFICA.rear_length;
/// Rear axle to the centre of the ego's box.
pub const EGO_CENTER_M: f64 = (EGO_FRONT_M - EGO_REAR_M) / 2.0;
/// Half the ego's width.
pub const EGO_HALF_WIDTH_M: f64 = sim::VehicleParameters::PACIFICA.width / 2.0;

/// Longitudinal motion: displacement since t = 0 and speed at time `t ≥ 0`.
pub trait Longitudinal {
    fn sv(&self, t: f64) -> (f64, f64);
}

/// One step of constant acceleration, stopping at standstill (no reversing) and at `v_max`.
fn step(s: f64, v: f64, a: f64, dt: f64, v_max: f64) -> (f64, f64) {
    if a < 0.0 && v + a * dt < 0.0 {
        (s + v * v / (-2.0 * a), 0.0)
    } else if a > 0.0 && v + a * dt > v_max {
        if v >= v_max {
            (s + v * dt, v)
        } else {
            let tt = (v_max - v) / a;
            (s + v * tt + 0.5 * a * tt * tt + v_max * (dt - tt), v_max)
        }
    } else {
        (s + v * dt + 0.5 * a * dt * dt, v + a * dt)
    }
}

/// Piecewise-constant acceleration from `v0`: `phases` are `(t_start, accel)`, sorted; before the first phase the
/// acceleration is 0. Speed never goes below 0 nor (while accelerating) above `v_max`.
#[derive(Clone, Debug)]
pub struct SpeedProfile {
    pub v0: f64,
    pub phases: Vec<(f64, f64)>,
    pub v_max: f64,
}

impl SpeedProfile {
    pub fn constant(v0: f64) -> SpeedProfile {
        SpeedProfile { v0, phases: Vec::new(), v_max: f64::INFINITY }
    }

    /// From `t`, accelerate at `a` (< 0 brakes).
    pub fn then(mut self, t: f64, a: f64) -> SpeedProfile {
        self.phases.push((t, a));
        self
    }

    pub fn capped(mut self, v_max: f64) -> SpeedProfile {
        self.v_max = v_max;
        self
    }
}

impl Longitudinal for SpeedProfile {
    fn sv(&self, t: f64) -> (f64, f64) {
        let (mut s, mut v, mut a, mut tc) = (0.0, self.v0, 0.0, 0.0);
        let mut i = 0;
        loop {
            while i < self.phases.len() && self.phases[i].0 <= tc {
                a = self.phases[i].1;
                i += 1;
            }
            let tn = if i < self.phases.len() { self.phases[i].0.min(t) } else { t };
            if tn > tc {
                (s, v) = step(s, v, a, tn - tc, self.v_max);
            }
            tc = tn;
            if tc >= t {
                return (s, v);
            }
        }
    }
}

/// A sampled longitudinal motion (from [`idm_follow`]).
#[derive(Clone, Debug)]
pub struct Table {
    dt: f64,
    s: Vec<f64>,
    v: Vec<f64>,
}

impl Longitudinal for Table {
    fn sv(&self, t: f64) -> (f64, f64) {
        let x = t / self.dt;
        let i = (x.floor() as usize).min(self.s.len() - 2);
        let f = (x - i as f64).clamp(0.0, 1.0);
        if f < 1e-9 {
            return (self.s[i], self.v[i]);
        }
        (self.s[i] + f * (self.s[i + 1] - self.s[i]), self.v[i] + f * (self.v[i + 1] - self.v[i]))
    }
}

/// Lateral offset over time: starts at `d0`, then each move `(t1, t2, target)` blends to `target` between `t1`
/// and `t2` with a quintic smoothstep (zero lateral speed and acceleration at both ends).
#[derive(Clone, Debug, Default)]
pub struct Lateral {
    pub d0: f64,
    pub moves: Vec<(f64, f64, f64)>,
}

impl Lateral {
    pub fn fixed(d0: f64) -> Lateral {
        Lateral { d0, moves: Vec::new() }
    }

    pub fn then(mut self, t1: f64, t2: f64, target: f64) -> Lateral {
        self.moves.push((t1, t2, target));
        self
    }

    /// Offset and its time derivative at `t`.
    pub fn at(&self, t: f64) -> (f64, f64) {
        let mut d = self.d0;
        for &(t1, t2, target) in &self.moves {
            if t >= t2 {
                d = target;
            } else if t > t1 {
                let u = (t - t1) / (t2 - t1);
                let q = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
                let dq = 30.0 * u * u * (1.0 - u) * (1.0 - u) / (t2 - t1);
                return (d + (target - d) * q, (target - d) * dq);
            } else {
                break;
            }
        }
        (d, 0.0)
    }
}

/// Kinematic state of a point moving along `path` at arc length `s` (speed `sdot`) with left offset `d` (rate
/// `ddot`): position, heading of motion, world velocity.
pub fn state_on(path: &Path, s: f64, sdot: f64, d: f64, ddot: f64) -> (Pose, [f64; 2]) {
    let p = path.pose(s);
    let k = path.curvature(s);
    let q = p.point(0.0, d);
    let along = sdot * (1.0 - k * d);
    let (sn, c) = p.h.sin_cos();
    let v = [along * c - ddot * sn, along * sn + ddot * c];
    let h = if ddot == 0.0 { p.h } else { p.h + ddot.atan2(along.max(0.5)) };
    (Pose::new(q[0], q[1], h), v)
}

/// Something the IDM follower keeps its distance to: the rear of it along the ego's path (arc length), its speed
/// along the path, and when it matters.
pub struct Obstacle {
    pub s_rear: Box<dyn Fn(f64) -> f64>,
    pub v: Box<dyn Fn(f64) -> f64>,
    pub t_on: f64,
    pub t_off: f64,
}

impl Obstacle {
    /// A standing obstacle at arc length `s_rear` from `t_on` to `t_off`.
    pub fn standing(s_rear: f64, t_on: f64, t_off: f64) -> Obstacle {
        Obstacle { s_rear: Box::new(move |_| s_rear), v: Box::new(|_| 0.0), t_on, t_off }
    }

    /// A vehicle on the ego's path: centre at `s0 + profile(t)`, `length` long.
    pub fn on_path(s0: f64, length: f64, profile: SpeedProfile) -> Obstacle {
        let p2 = profile.clone();
        Obstacle {
            s_rear: Box::new(move |t| s0 + profile.sv(t).0 - length / 2.0),
            v: Box::new(move |t| p2.sv(t).1),
            t_on: 0.0,
            t_off: f64::INFINITY,
        }
    }
}

/// IDM parameters (plus a jerk limit, so the follower brakes and accelerates smoothly).
#[derive(Clone, Copy, Debug)]
pub struct Idm {
    pub v_desired: f64,
    pub a_max: f64,
    pub b_comfort: f64,
    pub headway_s: f64,
    pub min_gap_m: f64,
    pub jerk_max: f64,
    pub a_min: f64,
}

impl Idm {
    pub fn new(v_desired: f64) -> Idm {
        Idm { v_desired, a_max: 1.4, b_comfort: 2.0, headway_s: 1.4, min_gap_m: 2.5, jerk_max: 5.0, a_min: -6.0 }
    }
}

/// Simulates an IDM follower from arc length `s_start` (rear axle), speed `v0`, acceleration `a0`, over 5 s.
pub fn idm_follow(idm: &Idm, s_start: f64, v0: f64, a0: f64, obstacles: &[Obstacle]) -> Table {
    let dt = 0.01;
    let n = 500;
    let (mut s, mut v, mut a) = (0.0, v0, a0);
    let mut ts = vec![s];
    let mut tv = vec![v];
    for i in 0..n {
        let t = i as f64 * dt;
        let mut cmd = idm.a_max * (1.0 - (v / idm.v_desired).powi(4));
        for o in obstacles.iter().filter(|o| t >= o.t_on && t < o.t_off) {
            let gap = ((o.s_rear)(t) - (s_start + s + EGO_FRONT_M)).max(0.1);
            let dv = v - (o.v)(t);
            let s_star =
                idm.min_gap_m + (v * idm.headway_s + v * dv / (2.0 * (idm.a_max * idm.b_comfort).sqrt())).max(0.0);
            cmd -= idm.a_max * (s_star / gap).powi(2);
        }
        let cmd = cmd.clamp(idm.a_min, idm.a_max);
        a += (cmd - a).clamp(-idm.jerk_max * dt, idm.jerk_max * dt);
        (s, v) = step(s, v, a, dt, f64::INFINITY);
        if v == 0.0 && a < 0.0 {
            a = 0.0;
        }
        ts.push(s);
        tv.push(v);
    }
    Table { dt, s: ts, v: tv }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_profile_stops_and_caps() {
        let p = SpeedProfile::constant(10.0).then(1.0, -5.0);
        let (s, v) = p.sv(4.0);
        assert_eq!(v, 0.0);
        assert!((s - (10.0 + 10.0)).abs() < 1e-12);
        let q = SpeedProfile::constant(10.0).then(0.0, 2.0).capped(12.0);
        let (s, v) = q.sv(3.0);
        assert_eq!(v, 12.0);
        assert!((s - (11.0 + 2.0 * 12.0)).abs() < 1e-9, "{s}");
    }

    #[test]
    fn lateral_blends_smoothly() {
        let l = Lateral::fixed(1.0).then(1.0, 3.0, -2.0);
        assert_eq!(l.at(0.5), (1.0, 0.0));
        assert!((l.at(2.0).0 - -0.5).abs() < 1e-12);
        assert_eq!(l.at(3.5), (-2.0, 0.0));
    }

    #[test]
    fn idm_stops_behind_a_standing_obstacle() {
        let t = idm_follow(&Idm::new(15.0), 0.0, 10.0, 0.0, &[Obstacle::standing(40.0, 0.0, f64::INFINITY)]);
        let (s, v) = t.sv(5.0);
        assert!(v < 2.5 && v < t.sv(4.0).1, "{v}");
        let gap = 40.0 - (s + EGO_FRONT_M);
        assert!(gap > 2.5 && gap < 8.0, "{gap}");
    }
}
