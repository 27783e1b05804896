use sim::format::parse_raw;
use sim::prepare::prepare;
use nalgebra::Vector2;
#[test]
fn dbg() {
    let name = std::env::var("CASE").unwrap();
    let dir = "/work/shared/golden/navsim-v1.1";
    let raw = parse_raw(&std::fs::read(format!("{dir}/{name}.json")).unwrap()).unwrap();
    let scenario = raw.into_scenario().unwrap();
    let prepared = prepare(&scenario).unwrap();
    let out = planner::pdm_closed(&scenario, &prepared).unwrap();
    let fc = planner::forecast::build_forecast(&scenario, &prepared.route_lanes);
    let obs = fc.scoring_observation();
    for o in &fc.objects { eprintln!("obj {} dxy {:?}", o.token, o.dxy); }
    let tmax: usize = std::env::var("TMAX").ok().and_then(|s| s.parse().ok()).unwrap_or(6);
    for p in 0..15 {
        let boxes = scorer::ego_box::ego_boxes(&out.proposals[p].states, &scenario.scoring_vehicle());
        let areas = scorer::ego_area::ego_areas(&boxes, &prepared.drivable_map, &prepared.on_route);
        for t in 0..tmax {
            let ego = &boxes[t];
            let (s, c) = ego.heading.sin_cos();
            let dxy = Vector2::new(c * ego.speed_mps, s * ego.speed_mps);
            for k in [0usize, 3, 6, 9] {
                let quad = ego.quad.translated(&(dxy * (k as f64 * 0.1)));
                for ob in &obs.frames[t + k] {
                    if quad.intersects(&ob.quad) {
                        let v = [ob.centroid.x - ego.rear_axle.x, ob.centroid.y - ego.rear_axle.y];
                        let n = (v[0]*v[0]+v[1]*v[1]).sqrt();
                        let ang = ((c*v[0]+s*v[1])/n).acos().to_degrees();
                        eprintln!("p{p} t{t} k{k} {} angle {ang:.6} areas {:?} speed {}", obs.tracks[ob.track].token, areas[t], ego.speed_mps);
                    }
                }
            }
        }
    }
}
#[test]
fn dbg2() {
    let name = std::env::var("CASE").unwrap();
    let dir = "/work/shared/golden/navsim-v1.1";
    let raw = parse_raw(&std::fs::read(format!("{dir}/{name}.json")).unwrap()).unwrap();
    let scenario = raw.into_scenario().unwrap();
    let prepared = prepare(&scenario).unwrap();
    let out = planner::pdm_closed(&scenario, &prepared).unwrap();
    let fc = planner::forecast::build_forecast(&scenario, &prepared.route_lanes);
    let obs = fc.scoring_observation();
    let exp: serde_json::Value = serde_json::from_slice(&std::fs::read(format!("{dir}/{name}.expected.json")).unwrap()).unwrap();
    let p: usize = std::env::var("P").unwrap().parse().unwrap();
    let t: usize = std::env::var("T").unwrap().parse().unwrap();
    let k: usize = std::env::var("K").unwrap().parse().unwrap();
    let es = &exp["pdm_closed_internal"]["states"][p][t];
    let mut row = [0.0; 11];
    for i in 0..11 { row[i] = es[i].as_f64().unwrap(); }
    let ours = out.proposals[p].states[t];
    eprintln!("ours {:?}\nexp  {:?}", &ours[..4], &row[..4]);
    for (label, st) in [("ours", ours), ("exp", row)] {
        let b = scorer::ego_box::EgoBox::from_state(&st, &scenario.scoring_vehicle());
        for ob in &obs.frames[t + k] {
            let ahead = scorer::relative_angle::is_agent_ahead(&b.rear_axle, b.heading, &ob.centroid);
            eprintln!("{label}: {} centroid {:?} ahead {ahead}", obs.tracks[ob.track].token, ob.centroid);
        }
    }
}
#[test]
fn dbg3() {
    let name = std::env::var("CASE").unwrap();
    let dir = "/work/shared/golden/navsim-v1.1";
    let raw = parse_raw(&std::fs::read(format!("{dir}/{name}.json")).unwrap()).unwrap();
    let scenario = raw.into_scenario().unwrap();
    let prepared = prepare(&scenario).unwrap();
    let fc = planner::forecast::build_forecast(&scenario, &prepared.route_lanes);
    let obs = fc.scoring_observation();
    let exp: serde_json::Value = serde_json::from_slice(&std::fs::read(format!("{dir}/{name}.expected.json")).unwrap()).unwrap();
    let t: usize = std::env::var("T").unwrap().parse().unwrap();
    let k: usize = std::env::var("K").unwrap().parse().unwrap();
    for p in 0..15 {
        let es = &exp["pdm_closed_internal"]["states"][p][t];
        let (x, y, h) = (es[0].as_f64().unwrap(), es[1].as_f64().unwrap(), es[2].as_f64().unwrap());
        let c = obs.frames[t + k][0].centroid;
        let v = [c.x - x, c.y - y];
        let variants = |fma_norm: bool, fma_dot: bool| {
            let nn = if fma_norm { v[1].mul_add(v[1], v[0] * v[0]) } else { v[0] * v[0] + v[1] * v[1] };
            let n = nn.sqrt();
            let u = [v[0] / n, v[1] / n];
            let e = [h.cos(), h.sin()];
            let d = if fma_dot { e[1].mul_add(u[1], e[0] * u[0]) } else { e[0] * u[0] + e[1] * u[1] };
            d
        };
        eprintln!("p{p}: ff {:e} nf {:e} fn {:e} nn {:e}", variants(true,true)-1.0, variants(false,true)-1.0, variants(true,false)-1.0, variants(false,false)-1.0);
    }
}
#[test]
fn dbg4() {
    let name = std::env::var("CASE").unwrap();
    let dir = "/work/shared/golden/navsim-v1.1";
    let raw = parse_raw(&std::fs::read(format!("{dir}/{name}.json")).unwrap()).unwrap();
    let scenario = raw.into_scenario().unwrap();
    let prepared = prepare(&scenario).unwrap();
    let fc = planner::forecast::build_forecast(&scenario, &prepared.route_lanes);
    let exp: serde_json::Value = serde_json::from_slice(&std::fs::read(format!("{dir}/{name}.expected.json")).unwrap()).unwrap();
    let t: usize = std::env::var("T").unwrap().parse().unwrap();
    let k: usize = std::env::var("K").unwrap().parse().unwrap();
    let tok = std::env::var("TOK").unwrap();
    let oi = fc.objects.iter().position(|o| o.token == tok).unwrap();
    let o = &fc.objects[oi];
    let sample = ((t + k) / 2) * 2;
    let q = o.quad_at_sample(sample);
    let dt = sample as f64 * 0.1;
    let cands = [
        ("geos", q.centroid()),
        ("mean", sim::Point::new((q.corners[0].x + q.corners[1].x + q.corners[2].x + q.corners[3].x) / 4.0, (q.corners[0].y + q.corners[1].y + q.corners[2].y + q.corners[3].y) / 4.0)),
        ("center", sim::Point::new(o.center.x + dt * o.dxy[0], o.center.y + dt * o.dxy[1])),
        ("geos_fma", geos_fma(&q.corners)),
        ("geos_ring_rev", sim::geometry::centroid_of_ring(&[q.corners[0], q.corners[3], q.corners[2], q.corners[1]])),
    ];
    for p in 0..5 {
        let es = &exp["pdm_closed_internal"]["states"][p][t];
        let (x, y, h) = (es[0].as_f64().unwrap(), es[1].as_f64().unwrap(), es[2].as_f64().unwrap());
        let mut line = format!("p{p}:");
        for (label, c) in &cands {
            let v = [c.x - x, c.y - y];
            let n = v[1].mul_add(v[1], v[0] * v[0]).sqrt();
            let u = [v[0] / n, v[1] / n];
            let d = h.sin().mul_add(u[1], h.cos() * u[0]);
            line += &format!(" {label} {:e}", d - 1.0);
        }
        eprintln!("{line}");
    }
}

fn geos_fma(ring: &[sim::Point]) -> sim::Point {
    let n = ring.len();
    let base = ring[0];
    let o = ring[0];
    let mut a = 0.0;
    for i in 0..n { let p = ring[i]; let q = ring[(i+1)%n]; a += (p.x - o.x) * (q.y - o.y) - (q.x - o.x) * (p.y - o.y); }
    let sign = if a > 0.0 { -1.0 } else { 1.0 };
    let (mut cx, mut cy, mut s2) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..n {
        let p1 = ring[i]; let p2 = ring[(i+1)%n];
        let tx = base.x + p1.x + p2.x; let ty = base.y + p1.y + p2.y;
        let cd = (p2.x - base.x) * (p1.y - base.y);
        let a2 = (p1.x - base.x).mul_add(p2.y - base.y, -cd);
        let t = sign * a2;
        cx = t.mul_add(tx, cx); cy = t.mul_add(ty, cy);
        s2 = sign.mul_add(a2, s2);
    }
    sim::Point::new(cx / 3.0 / s2, cy / 3.0 / s2)
}
#[test]
fn dbg5() {
    let name = std::env::var("CASE").unwrap();
    let dir = "/work/shared/golden/navsim-v1.1";
    let raw = parse_raw(&std::fs::read(format!("{dir}/{name}.json")).unwrap()).unwrap();
    let scenario = raw.into_scenario().unwrap();
    let prepared = prepare(&scenario).unwrap();
    let out = planner::pdm_closed(&scenario, &prepared).unwrap();
    let exp: serde_json::Value = serde_json::from_slice(&std::fs::read(format!("{dir}/{name}.expected.json")).unwrap()).unwrap();
    let e = exp["dump"]["pdm_closed_trajectory_10hz"].as_array().unwrap();
    let cl = prepared.centerline.as_ref().unwrap();
    let path = planner::path::PdmPath::new(&cl.discrete);
    eprintln!("sel {} len {} npts {}", out.selected_index, path.length(), cl.discrete.len());
    for (t, (p, ee)) in out.trajectory_10hz.iter().zip(e).enumerate() {
        let (x, y) = (ee[0].as_f64().unwrap(), ee[1].as_f64().unwrap());
        let s = path.project(&sim::Point::new(p.x, p.y));
        let se = path.project(&sim::Point::new(x, y));
        eprintln!("t{t} dx {:.3e} dy {:.3e} s {s} se {se}", p.x - x, p.y - y);
    }
}
