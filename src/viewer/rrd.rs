//! The Rerun recording writer (feature `viewer`). Entity layout: README "Viewing rollouts".
//!
//! Coordinates: the 2D views draw +y downwards, so a world point (x, y) is logged as (x − x₀, −(y − y₀)) with
//! (x₀, y₀) the ego's initial rear axle: north stays up, and the f32 positions keep millimetre precision on
//! UTM-sized coordinates. The origin is written in the scene's metrics text.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::Context;
use rerun::{Color, LineStrips2D, Points2D, RecordingStream, Scalars, SeriesLines, TextDocument};

use scorer::ego_box::EgoBox;
use scorer::metrics::comfort::{self, ComfortSignals};
use sim::drivable_map::MapLayer;
use sim::geometry::{Point, Quad};
use sim::observation::{Observation, ObservedBox};
use sim::scenario::{AgentKind, Scenario};
use sim::state::{idx, Pose2, StateRow};
use sim::{DT_S, NUM_STATES};

use crate::evaluate::{CandidateRollout, SceneEvaluation};

/// Application id of every recording.
pub const APP_ID: &str = "s2sim";

/// The timelines: a step index and the scene time in seconds.
pub const TIMELINE_STEP: &str = "step";
pub const TIMELINE_TIME: &str = "sim_time";

const GREY: [u8; 3] = [130, 130, 130];
const ROUTE: [u8; 3] = [60, 200, 255];
const REFERENCE: [u8; 3] = [40, 220, 40];
const COLLISION: [u8; 3] = [255, 30, 30];
const OFF_ROAD: [u8; 3] = [255, 230, 0];
const TTC: [u8; 3] = [255, 110, 60];
const CANDIDATE_PALETTE: [[u8; 3]; 6] =
    [[60, 130, 255], [190, 90, 255], [0, 210, 210], [255, 120, 180], [160, 160, 255], [120, 200, 120]];

fn color(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

fn kind_color(kind: AgentKind) -> [u8; 3] {
    match kind {
        AgentKind::Vehicle => [255, 170, 0],
        AgentKind::Pedestrian => [255, 80, 200],
        AgentKind::Bicycle => [0, 220, 120],
        AgentKind::TrafficCone => [255, 120, 0],
        AgentKind::Barrier => [200, 200, 200],
        AgentKind::CzoneSign => [200, 200, 90],
        AgentKind::GenericObject => [170, 170, 170],
    }
}

/// Entity-path-safe name: ASCII letters, digits, `_`, `-`, `.`; anything else becomes `_`.
pub fn entity_name(s: &str) -> String {
    let out: String = s
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.' { c } else { '_' })
        .collect();
    if out.is_empty() {
        "_".into()
    } else {
        out
    }
}

/// Margin around the rollouts' bounding box that the map and the objects are cut to (m).
pub const WINDOW_MARGIN_M: f64 = 20.0;

/// World → logged 2D coordinates of one scene, and the scene window the map and objects are cut to.
#[derive(Clone, Copy)]
struct Frame {
    x0: f64,
    y0: f64,
    min: [f64; 2],
    max: [f64; 2],
}

impl Frame {
    /// Origin at `origin`; window = bounding box of `points` widened by [`WINDOW_MARGIN_M`].
    fn new(origin: &Pose2, points: impl IntoIterator<Item = (f64, f64)>) -> Frame {
        let mut min = [origin.x, origin.y];
        let mut max = min;
        for (x, y) in points {
            if x.is_finite() && y.is_finite() {
                min = [min[0].min(x), min[1].min(y)];
                max = [max[0].max(x), max[1].max(y)];
            }
        }
        let m = WINDOW_MARGIN_M;
        Frame { x0: origin.x, y0: origin.y, min: [min[0] - m, min[1] - m], max: [max[0] + m, max[1] + m] }
    }

    fn p(&self, x: f64, y: f64) -> [f32; 2] {
        [(x - self.x0) as f32, (self.y0 - y) as f32]
    }

    fn pt(&self, p: &Point) -> [f32; 2] {
        self.p(p.x, p.y)
    }

    fn inside(&self, p: &Point) -> bool {
        p.x >= self.min[0] && p.x <= self.max[0] && p.y >= self.min[1] && p.y <= self.max[1]
    }

    /// The parts of a polyline (a ring when `closed`) inside the window (Liang–Barsky per segment), as strips.
    fn clip(&self, pts: &[Point], closed: bool) -> Vec<Vec<[f32; 2]>> {
        let mut out: Vec<Vec<[f32; 2]>> = Vec::new();
        let n = pts.len();
        let segments = if closed && n > 2 { n } else { n.saturating_sub(1) };
        let mut last: Option<(f64, f64)> = None;
        for i in 0..segments {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            let Some((p, q)) = self.clip_segment((a.x, a.y), (b.x, b.y)) else {
                last = None;
                continue;
            };
            if last != Some(p) {
                out.push(vec![self.p(p.0, p.1)]);
            }
            out.last_mut().expect("strip").push(self.p(q.0, q.1));
            last = Some(q);
        }
        out
    }

    fn clip_segment(&self, a: (f64, f64), b: (f64, f64)) -> Option<((f64, f64), (f64, f64))> {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        for (p, q) in
            [(-dx, a.0 - self.min[0]), (dx, self.max[0] - a.0), (-dy, a.1 - self.min[1]), (dy, self.max[1] - a.1)]
        {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        if t0 > t1 {
            return None;
        }
        let at = |t: f64| {
            if t == 0.0 {
                a
            } else if t == 1.0 {
                b
            } else {
                (a.0 + t * dx, a.1 + t * dy)
            }
        };
        Some((at(t0), at(t1)))
    }

    /// A box outline with a heading tick: centre → front middle → FL, RL, RR, FR → front middle.
    fn oriented_box(&self, quad: &Quad, center: &Point) -> Vec<[f32; 2]> {
        let [fl, rl, rr, fr] = quad.corners;
        let fm = Point::new((fl.x + fr.x) / 2.0, (fl.y + fr.y) / 2.0);
        vec![self.pt(center), self.pt(&fm), self.pt(&fl), self.pt(&rl), self.pt(&rr), self.pt(&fr), self.pt(&fm)]
    }
}

/// A recording streamed to an `.rrd` file.
pub struct RrdWriter {
    rec: RecordingStream,
    /// Root paths of the scenes logged, for the layout written by [`RrdWriter::finish`].
    scenes: Mutex<Vec<String>>,
    logged: AtomicUsize,
    /// Scene time (s) the layout opens at, looping over [t, t + 0.09 s] (`view --focus-time`).
    pub focus_time_s: Option<f64>,
}

impl RrdWriter {
    /// Creates (truncates) the file.
    pub fn create(path: &Path) -> anyhow::Result<RrdWriter> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let rec = rerun::RecordingStreamBuilder::new(APP_ID)
            .save(path)
            .with_context(|| format!("creating the recording {}", path.display()))?;
        Ok(RrdWriter { rec, scenes: Mutex::new(Vec::new()), logged: AtomicUsize::new(0), focus_time_s: None })
    }

    pub fn logged(&self) -> usize {
        self.logged.load(Ordering::Relaxed)
    }

    /// Logs one evaluated scene under `/scenes/<token>` (from any thread: time is per thread in rerun).
    pub fn log_scene(&self, scenario: &Scenario, eval: &SceneEvaluation) -> anyhow::Result<()> {
        let root = format!("scenes/{}", entity_name(&scenario.token));
        let r = SceneLogger {
            rec: &self.rec,
            root: &root,
            frame: scene_frame(scenario, eval),
            scenario,
            eval,
            signals: eval.candidates.iter().map(|c| signals_of(&c.simulated_states)).collect(),
        };
        let result = r.log();
        self.rec.reset_time();
        result?;
        self.scenes.lock().expect("scene list").push(root);
        self.logged.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// Sends the layout (one tab per scene: map view, plots, metrics) and flushes everything to the file.
    pub fn finish(self) -> anyhow::Result<()> {
        use rerun::blueprint::components::{LoopMode, PanelState, PlayState};
        use rerun::blueprint::{
            Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial2DView, Tabs, TextDocumentView,
            TimePanel, TimeSeriesView, Vertical,
        };
        use rerun::blueprint::{BlueprintPanel, SelectionPanel};
        let mut scenes = self.scenes.into_inner().expect("scene list");
        scenes.sort();
        if !scenes.is_empty() {
            let tabs: Vec<_> = scenes
                .iter()
                .map(|root| {
                    let name = root.trim_start_matches("scenes/").to_string();
                    let plot = |signal: &str| -> ContainerLike {
                        TimeSeriesView::new(signal).with_origin(format!("/{root}/plots/{signal}")).into()
                    };
                    Horizontal::new([
                        Spatial2DView::new(format!("{name}: scene")).with_origin(format!("/{root}/world")).into(),
                        Vertical::new([
                            plot("speed"),
                            plot("lon_accel"),
                            plot("lon_jerk"),
                            Tabs::new([plot("yaw_rate"), plot("lat_accel"), plot("jerk_metric"), plot("yaw_accel")])
                                .into(),
                            TextDocumentView::new("metrics").with_origin(format!("/{root}/metrics")).into(),
                        ])
                        .with_row_shares([1.0, 1.0, 1.0, 1.0, 2.2])
                        .into(),
                    ])
                    .with_column_shares([0.6, 0.4])
                    .with_name(name)
                    .into()
                })
                .collect();
            let mut time_panel = TimePanel::new().with_timeline(TIMELINE_TIME);
            if let Some(t) = self.focus_time_s {
                // Play fast (reaching t in about half a second), then loop over [t, t + 0.09 s] (the step at t).
                time_panel = time_panel
                    .with_time_selection(rerun::time::TimeInt::from_secs(t)..=rerun::time::TimeInt::from_secs(t + 0.09))
                    .with_loop_mode(LoopMode::Selection)
                    .with_playback_speed((t / 0.5).max(1.0))
                    .with_play_state(PlayState::Playing);
            }
            // The side panels start collapsed so the scene gets the room (one click reopens them).
            Blueprint::new(Tabs::new(tabs))
                .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
                .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
                .with_time_panel(time_panel)
                .send(&self.rec, BlueprintActivation { make_active: true, make_default: true })
                .context("sending the layout")?;
        }
        self.rec.flush_blocking().context("flushing the recording")?;
        Ok(())
    }
}

struct SceneLogger<'a> {
    rec: &'a RecordingStream,
    root: &'a str,
    frame: Frame,
    scenario: &'a Scenario,
    eval: &'a SceneEvaluation,
    /// Per candidate: the comfort signals as the checks see them.
    signals: Vec<ComfortSignals>,
}

type Res = Result<(), rerun::RecordingStreamError>;

impl SceneLogger<'_> {
    fn path(&self, sub: &str) -> String {
        format!("{}/{sub}", self.root)
    }

    fn log(&self) -> Res {
        self.log_map()?;
        self.log_static_rollouts()?;
        self.log_series_styles()?;
        self.log_metrics_text()?;
        for step in 0..NUM_STATES {
            self.rec.set_time_sequence(TIMELINE_STEP, step as i64);
            self.rec.set_duration_secs(TIMELINE_TIME, step as f64 * DT_S);
            self.log_step(step)?;
        }
        Ok(())
    }

    fn candidate_path(&self, c: &CandidateRollout, sub: &str) -> String {
        self.path(&format!("world/candidates/{}/{sub}", entity_name(&c.name)))
    }

    fn candidate_color(&self, i: usize) -> [u8; 3] {
        CANDIDATE_PALETTE[i % CANDIDATE_PALETTE.len()]
    }

    // ---- static ----

    fn log_map(&self) -> Res {
        let f = self.frame;
        let map = &self.scenario.map;
        // (strips, labels) per layer; a polygon or line cut by the window may give several strips.
        type Layer = (Vec<Vec<[f32; 2]>>, Vec<String>);
        let add = |layer: &mut Layer, pts: &[Point], closed: bool, label: &str| {
            for strip in f.clip(pts, closed) {
                layer.0.push(strip);
                layer.1.push(label.to_string());
            }
        };
        let (mut roadblocks, mut connectors, mut intersections, mut carparks): (Layer, Layer, Layer, Layer) =
            Default::default();
        let (mut lanes, mut lane_connectors): (Layer, Layer) = Default::default();
        for rb in &map.roadblocks {
            add(if rb.connector { &mut connectors } else { &mut roadblocks }, rb.polygon.ring(), true, &rb.id);
            for lane in &rb.lanes {
                add(
                    if rb.connector { &mut lane_connectors } else { &mut lanes },
                    lane.baseline_points(),
                    false,
                    &lane.id,
                );
            }
        }
        for a in &map.intersections {
            add(&mut intersections, a.polygon.ring(), true, &a.id);
        }
        for a in &map.carparks {
            add(&mut carparks, a.polygon.ring(), true, &a.id);
        }
        let layers: [(&str, Layer, [u8; 3], f32, f32); 6] = [
            ("drivable/roadblocks", roadblocks, GREY, 0.15, 1.0),
            ("drivable/roadblock_connectors", connectors, [110, 110, 160], 0.15, 1.0),
            ("drivable/intersections", intersections, [170, 120, 60], 0.15, 1.0),
            ("drivable/carparks", carparks, [80, 150, 80], 0.15, 1.0),
            ("lanes", lanes, [200, 200, 200], 0.06, 2.0),
            ("lane_connectors", lane_connectors, [150, 150, 220], 0.06, 2.0),
        ];
        for (name, (strips, ids), c, radius, order) in layers {
            if !strips.is_empty() {
                self.rec.log_static(
                    self.path(&format!("world/map/{name}")),
                    &LineStrips2D::new(strips)
                        .with_colors([color(c)])
                        .with_radii([radius])
                        .with_labels(ids)
                        .with_show_labels(false)
                        .with_draw_order(order),
                )?;
            }
        }
        // Red traffic lights: the lane connectors they close.
        let mut red: Layer = Default::default();
        for t in self.scenario.traffic_lights.iter().filter(|t| t.red) {
            if let Some(r) = map.lane_ref(&t.lane_connector_id) {
                add(&mut red, map.lane(r).baseline_points(), false, &t.lane_connector_id);
            }
        }
        if !red.0.is_empty() {
            self.rec.log_static(
                self.path("world/map/red_lights"),
                &LineStrips2D::new(red.0)
                    .with_colors([color([255, 0, 0])])
                    .with_radii([0.25])
                    .with_labels(red.1)
                    .with_show_labels(false)
                    .with_draw_order(3.0),
            )?;
        }
        if let Some(c) = &self.eval.prepared.centerline {
            let strips = f.clip(c.line.points(), false);
            if !strips.is_empty() {
                self.rec.log_static(
                    self.path("world/map/route_centerline"),
                    &LineStrips2D::new(strips).with_colors([color(ROUTE)]).with_radii([0.25]).with_draw_order(3.0),
                )?;
            }
        }
        // The scorer's drivable map (polygons within 100 m, by nuPlan layer), for the area checks.
        let mut by_layer: Vec<(MapLayer, Layer)> = Vec::new();
        for e in &self.eval.prepared.drivable_map.entries {
            let slot = match by_layer.iter().position(|(l, _)| *l == e.layer) {
                Some(i) => i,
                None => {
                    by_layer.push((e.layer, Default::default()));
                    by_layer.len() - 1
                }
            };
            add(&mut by_layer[slot].1, e.polygon.ring(), true, &e.token);
        }
        for (layer, (strips, tokens)) in by_layer {
            if strips.is_empty() {
                continue;
            }
            self.rec.log_static(
                self.path(&format!("world/map/scorer_drivable_map/{}", layer.as_str().to_ascii_lowercase())),
                &LineStrips2D::new(strips)
                    .with_colors([Color::from_unmultiplied_rgba(255, 255, 255, 40)])
                    .with_radii([0.04])
                    .with_labels(tokens)
                    .with_show_labels(false)
                    .with_draw_order(0.5),
            )?;
        }
        Ok(())
    }

    fn path_of_states(&self, states: &[StateRow]) -> Vec<[f32; 2]> {
        states.iter().map(|s| self.frame.p(s[idx::X], s[idx::Y])).collect()
    }

    fn log_static_rollouts(&self) -> Res {
        let f = self.frame;
        let ego = &self.scenario.ego.rear_axle;
        for (i, c) in self.eval.candidates.iter().enumerate() {
            let col = color(self.candidate_color(i));
            let traj = &self.scenario.candidates.iter().find(|k| k.name == c.name).map(|k| &k.trajectory);
            if let Some(traj) = traj {
                let poses: Vec<Pose2> = traj.poses.iter().map(|p| ego.compose(p)).collect();
                let labels: Vec<String> =
                    (1..=poses.len()).map(|k| format!("{:.1} s", k as f64 * traj.interval_length_s)).collect();
                self.rec.log_static(
                    self.candidate_path(c, "poses"),
                    &Points2D::new(poses.iter().map(|p| f.p(p.x, p.y)))
                        .with_colors([col])
                        .with_radii([0.45])
                        .with_labels(labels)
                        .with_show_labels(false)
                        .with_draw_order(6.0),
                )?;
            }
            let sim = self.path_of_states(&c.simulated_states);
            self.rec.log_static(
                self.candidate_path(c, "simulated_path"),
                &LineStrips2D::new([sim.clone()]).with_colors([col]).with_radii([0.08]).with_draw_order(5.0),
            )?;
            self.rec.log_static(
                self.candidate_path(c, "simulated_states"),
                &Points2D::new(sim).with_colors([col]).with_radii([0.15]).with_draw_order(5.0),
            )?;
            self.rec.log_static(
                self.candidate_path(c, "reference_states"),
                &LineStrips2D::new([self.path_of_states(&c.reference_states)])
                    .with_colors([Color::from_unmultiplied_rgba(255, 255, 255, 90)])
                    .with_radii([0.05])
                    .with_draw_order(4.5),
            )?;
        }
        if let Some(pdm) = &self.eval.reference.pdm_closed {
            self.rec.log_static(
                self.path("world/reference/pdm_closed_trajectory"),
                &LineStrips2D::new([pdm.trajectory_10hz.iter().map(|p| f.p(p.x, p.y)).collect::<Vec<_>>()])
                    .with_colors([color(REFERENCE)])
                    .with_radii([0.06])
                    .with_draw_order(4.0),
            )?;
        }
        if let Some((states, _)) = &self.eval.reference.rollout {
            self.rec.log_static(
                self.path("world/reference/simulated_path"),
                &LineStrips2D::new([self.path_of_states(states)])
                    .with_colors([color(REFERENCE)])
                    .with_radii([0.1])
                    .with_draw_order(4.0),
            )?;
        }
        Ok(())
    }

    fn log_series_styles(&self) -> Res {
        for (i, c) in self.eval.candidates.iter().enumerate() {
            for (name, bounds) in SIGNALS {
                let mut names = vec![c.name.clone()];
                let mut colors = vec![color(self.candidate_color(i))];
                if bounds.is_some() {
                    names.extend(["min".to_string(), "max".to_string()]);
                    colors.extend([color([255, 80, 80]), color([255, 80, 80])]);
                }
                self.rec.log_static(
                    self.path(&format!("plots/{name}/{}", entity_name(&c.name))),
                    &SeriesLines::new().with_names(names).with_colors(colors),
                )?;
            }
        }
        Ok(())
    }

    fn log_metrics_text(&self) -> Res {
        self.rec.log_static(self.path("metrics"), &TextDocument::from_markdown(self.metrics_markdown()))
    }

    fn metrics_markdown(&self) -> String {
        use std::fmt::Write;
        let s = self.scenario;
        let e = self.eval;
        let mut m = String::new();
        let _ = writeln!(m, "# {}\n", s.token);
        let _ =
            writeln!(m, "| candidate | NC | DAC | DDC | EP | TTC | C | **PDMS** |\n|---|---|---|---|---|---|---|---|");
        for c in &e.candidates {
            let p = &c.score;
            let _ = writeln!(
                m,
                "| {} | {} | {} | {} | {:.4} | {} | {} | **{:.4}** |",
                c.name, p.nc, p.dac, p.ddc, p.ep, p.ttc, p.comfort, p.pdms
            );
        }
        let _ = writeln!(
            m,
            "\nReference ({}): weighted progress {:.3} m (raw {:.3} m, NC {}, DAC {}).",
            match &s.reference {
                sim::scenario::Reference::PdmClosed => "PDM-Closed",
                sim::scenario::Reference::Progress { .. } => "given progress",
                sim::scenario::Reference::Poses(_) => "given poses",
            },
            e.reference.weighted_progress_m,
            e.reference.entry.raw_progress_m,
            e.reference.entry.nc,
            e.reference.entry.dac
        );
        for c in &e.candidates {
            let mt = &c.metrics;
            let _ = writeln!(m, "\n## {}\n", c.name);
            let _ = writeln!(m, "- raw progress {:.3} m, NC·DAC {}", mt.raw_progress_m, mt.multiplicative());
            match mt.collision.first_at_fault_step {
                Some(step) => {
                    let ev = mt.collision.events.iter().find(|ev| ev.at_fault && ev.step == step);
                    let what = ev
                        .map(|ev| format!("{:?} with `{}`", ev.kind, e.prepared.observation.tracks[ev.track].token))
                        .unwrap_or_default();
                    let _ = writeln!(
                        m,
                        "- **first at-fault collision** at step {step} ({:.1} s): {what}",
                        step as f64 * DT_S
                    );
                }
                None => {
                    let _ = writeln!(m, "- no at-fault collision");
                }
            }
            match (mt.ttc_detail.first_violation_step, mt.ttc_detail.first_violation_offset) {
                (Some(t), k) => {
                    let _ = writeln!(
                        m,
                        "- **TTC violated** at step {t} ({:.1} s), projection +{:.1} s",
                        t as f64 * DT_S,
                        k.unwrap_or(0) as f64 * DT_S
                    );
                }
                _ => {
                    let _ = writeln!(m, "- TTC within bound");
                }
            }
            let off: Vec<usize> =
                mt.ego_areas.iter().enumerate().filter(|(_, a)| a.non_drivable_area).map(|(i, _)| i).collect();
            if off.is_empty() {
                let _ = writeln!(m, "- on the drivable area at every step");
            } else {
                let _ = writeln!(
                    m,
                    "- **off road** at {} steps, first step {} ({:.1} s)",
                    off.len(),
                    off[0],
                    off[0] as f64 * DT_S
                );
            }
            let cc = &mt.comfort_checks;
            let _ = writeln!(
                m,
                "- comfort checks: lon_accel {}, lat_accel {}, jerk_metric {}, lon_jerk {}, yaw_accel {}, yaw_rate {}",
                ok(cc.lon_accel),
                ok(cc.lat_accel),
                ok(cc.jerk_metric),
                ok(cc.lon_jerk),
                ok(cc.yaw_accel),
                ok(cc.yaw_rate)
            );
            let _ = writeln!(m, "- DDC worst 1 s oncoming window {:.3} m", mt.ddc_worst_window_m);
        }
        let _ = writeln!(
            m,
            "\nView frame: origin at the ego's initial rear axle ({:.3}, {:.3}); logged y = −(y − y₀) so north is up.",
            self.frame.x0, self.frame.y0
        );
        m
    }

    // ---- per step ----

    fn log_step(&self, step: usize) -> Res {
        let obs = &self.eval.prepared.observation;
        if step < obs.num_frames() {
            let frame: Vec<&ObservedBox> = obs.frame(step).collect();
            self.log_objects(obs, &frame)?;
        }
        for (i, c) in self.eval.candidates.iter().enumerate() {
            self.log_candidate_step(i, c, step)?;
        }
        if let Some((_, m)) = &self.eval.reference.rollout {
            if let Some(b) = m.boxes.get(step) {
                self.rec.log(
                    self.path("world/reference/ego"),
                    &LineStrips2D::new([self.frame.oriented_box(&b.quad, &b.center)])
                        .with_colors([color(REFERENCE)])
                        .with_radii([0.08])
                        .with_labels(["PDM-Closed".to_string()])
                        .with_show_labels(false)
                        .with_draw_order(7.0),
                )?;
            }
        }
        Ok(())
    }

    fn log_objects(&self, obs: &Observation, frame: &[&ObservedBox]) -> Res {
        // One entity per agent type, one for all static objects (each still coloured by its type).
        let groups: [(&str, fn(AgentKind) -> bool); 4] = [
            ("agents/vehicle", |k| k == AgentKind::Vehicle),
            ("agents/pedestrian", |k| k == AgentKind::Pedestrian),
            ("agents/bicycle", |k| k == AgentKind::Bicycle),
            ("static_objects", |k| !k.is_agent()),
        ];
        for (name, pick) in groups {
            let boxes: Vec<&ObservedBox> = frame
                .iter()
                .copied()
                .filter(|b| pick(obs.tracks[b.track].kind) && self.frame.inside(&b.center))
                .collect();
            let path = self.path(&format!("world/{name}"));
            if boxes.is_empty() {
                // Clear what an earlier step showed (nothing is logged for a group that never appears).
                let appears = (0..obs.num_frames()).any(|f| {
                    (0..obs.frame_len(f)).any(|i| obs.track_of(f, i).is_some_and(|t| pick(obs.tracks[t].kind)))
                });
                if appears {
                    self.rec.log(path, &rerun::Clear::flat())?;
                }
                continue;
            }
            self.rec.log(
                path,
                &LineStrips2D::new(boxes.iter().map(|b| self.frame.oriented_box(&b.quad, &b.center)))
                    .with_colors(boxes.iter().map(|b| color(kind_color(obs.tracks[b.track].kind))))
                    .with_labels(boxes.iter().map(|b| obs.tracks[b.track].token.to_string()))
                    .with_radii([0.08])
                    .with_draw_order(8.0),
            )?;
        }
        Ok(())
    }

    fn log_candidate_step(&self, i: usize, c: &CandidateRollout, step: usize) -> Res {
        let m = &c.metrics;
        let Some(b) = m.boxes.get(step) else { return Ok(()) };
        let col = color(self.candidate_color(i));
        self.rec.log(
            self.candidate_path(c, "ego"),
            &LineStrips2D::new([self.frame.oriented_box(&b.quad, &b.center)])
                .with_colors([col])
                .with_radii([0.12])
                .with_labels([c.name.clone()])
                .with_draw_order(9.0),
        )?;
        // Off-road marker, shown while the footprint is off the drivable area.
        let off_road = m.ego_areas.get(step).is_some_and(|a| a.non_drivable_area);
        if off_road {
            self.rec.log(
                self.candidate_path(c, "off_road"),
                &Points2D::new([self.frame.pt(&b.center)])
                    .with_colors([color(OFF_ROAD)])
                    .with_radii([0.8])
                    .with_labels([format!("off road {:.1} s", step as f64 * DT_S)])
                    .with_draw_order(10.0),
            )?;
        } else if step > 0 && m.ego_areas.get(step - 1).is_some_and(|a| a.non_drivable_area) {
            self.rec.log(self.candidate_path(c, "off_road"), &rerun::Clear::flat())?;
        }
        if m.collision.first_at_fault_step == Some(step) {
            self.log_collision(c, b, step)?;
        }
        if m.ttc_detail.first_violation_step == Some(step) {
            self.log_ttc(c, b, step)?;
        }
        self.log_signals(i, c, step)?;
        Ok(())
    }

    fn log_collision(&self, c: &CandidateRollout, b: &EgoBox, step: usize) -> Res {
        let obs = &self.eval.prepared.observation;
        let ev = c.metrics.collision.events.iter().find(|ev| ev.at_fault && ev.step == step);
        let other = ev.map(|ev| obs.tracks[ev.track].token.clone()).unwrap_or_default();
        let kind = ev.map(|ev| format!("{:?}", ev.kind)).unwrap_or_default();
        self.rec.log(
            self.candidate_path(c, "collision"),
            &Points2D::new([self.frame.pt(&b.center)])
                .with_colors([color(COLLISION)])
                .with_radii([1.2])
                .with_labels([format!("at-fault collision {:.1} s: {kind} with {other}", step as f64 * DT_S)])
                .with_draw_order(11.0),
        )?;
        if let Some(ev) = ev {
            if let Some(ob) = obs.frame(step).find(|o| o.track == ev.track) {
                self.rec.log(
                    self.candidate_path(c, "collision_object"),
                    &LineStrips2D::new([self.frame.oriented_box(&ob.quad, &ob.center)])
                        .with_colors([color(COLLISION)])
                        .with_radii([0.2])
                        .with_draw_order(11.0),
                )?;
            }
        }
        Ok(())
    }

    /// The ego box shifted by speed·k·0.1 s for k = 0, 3, 6, 9 (the TTC projections) and the objects of frame
    /// step + k it meets.
    fn log_ttc(&self, c: &CandidateRollout, b: &EgoBox, step: usize) -> Res {
        let obs = &self.eval.prepared.observation;
        let (s, co) = b.heading.sin_cos();
        let mut strips = Vec::new();
        let mut labels = Vec::new();
        let mut hit_strips = Vec::new();
        let mut hit_labels = Vec::new();
        for k in scorer::metrics::ttc::OFFSETS_STEPS {
            let dt = k as f64 * DT_S;
            let (dx, dy) = (co * b.speed_mps * dt, s * b.speed_mps * dt);
            let quad = Quad { corners: b.quad.corners.map(|p| Point::new(p.x + dx, p.y + dy)) };
            let center = Point::new(b.center.x + dx, b.center.y + dy);
            strips.push(self.frame.oriented_box(&quad, &center));
            labels.push(format!("+{dt:.1} s"));
            for ob in obs.frame(step + k).filter(|o| quad.intersects(&o.quad)) {
                hit_strips.push(self.frame.oriented_box(&ob.quad, &ob.center));
                hit_labels.push(format!("{} @ +{dt:.1} s", obs.tracks[ob.track].token));
            }
        }
        self.rec.log(
            self.candidate_path(c, "ttc_projection"),
            &LineStrips2D::new(strips)
                .with_colors([color(TTC)])
                .with_radii([0.07])
                .with_labels(labels)
                .with_show_labels(false)
                .with_draw_order(10.0),
        )?;
        if !hit_strips.is_empty() {
            self.rec.log(
                self.candidate_path(c, "ttc_objects"),
                &LineStrips2D::new(hit_strips)
                    .with_colors([color(TTC)])
                    .with_radii([0.15])
                    .with_labels(hit_labels)
                    .with_draw_order(10.0),
            )?;
        }
        Ok(())
    }

    fn log_signals(&self, i: usize, c: &CandidateRollout, step: usize) -> Res {
        let signals = &self.signals[i];
        let speed = c.metrics.boxes.get(step).map(|b| b.speed_mps).unwrap_or(f64::NAN);
        for (name, bounds) in SIGNALS {
            let v = match name {
                "speed" => speed,
                "lon_accel" => at(&signals.lon_accel, step),
                "lat_accel" => at(&signals.lat_accel, step),
                "jerk_metric" => at(&signals.jerk_metric, step),
                "lon_jerk" => at(&signals.lon_jerk, step),
                "yaw_accel" => at(&signals.yaw_accel, step),
                "yaw_rate" => at(&signals.yaw_rate, step),
                _ => f64::NAN,
            };
            let path = self.path(&format!("plots/{name}/{}", entity_name(&c.name)));
            match bounds {
                Some((lo, hi)) => self.rec.log(path, &Scalars::new([v, lo, hi]))?,
                None => self.rec.log(path, &Scalars::new([v]))?,
            }
        }
        Ok(())
    }
}

fn ok(b: bool) -> &'static str {
    if b {
        "ok"
    } else {
        "**FAIL**"
    }
}

fn at(v: &[f64], i: usize) -> f64 {
    v.get(i).copied().unwrap_or(f64::NAN)
}

/// The per-step signals and their comfort bounds (open intervals; `None`: no bound).
const SIGNALS: [(&str, Option<(f64, f64)>); 7] = [
    ("speed", None),
    ("lon_accel", Some((comfort::LON_ACCEL_MIN_MPS2, comfort::LON_ACCEL_MAX_MPS2))),
    ("lat_accel", Some((-comfort::LAT_ACCEL_ABS_MAX_MPS2, comfort::LAT_ACCEL_ABS_MAX_MPS2))),
    ("jerk_metric", Some((-comfort::JERK_METRIC_ABS_MAX_MPS3, comfort::JERK_METRIC_ABS_MAX_MPS3))),
    ("lon_jerk", Some((-comfort::LON_JERK_ABS_MAX_MPS3, comfort::LON_JERK_ABS_MAX_MPS3))),
    ("yaw_accel", Some((-comfort::YAW_ACCEL_ABS_MAX_RADPS2, comfort::YAW_ACCEL_ABS_MAX_RADPS2))),
    ("yaw_rate", Some((-comfort::YAW_RATE_ABS_MAX_RADPS, comfort::YAW_RATE_ABS_MAX_RADPS))),
];

/// The scene frame: origin at the ego's initial rear axle, window around every rollout and pose of the scene.
fn scene_frame(scenario: &Scenario, eval: &SceneEvaluation) -> Frame {
    let ego = scenario.ego.rear_axle;
    let mut pts: Vec<(f64, f64)> = Vec::new();
    for c in &eval.candidates {
        pts.extend(c.simulated_states.iter().chain(&c.reference_states).map(|s| (s[idx::X], s[idx::Y])));
    }
    for c in &scenario.candidates {
        pts.extend(c.trajectory.poses.iter().map(|p| ego.compose(p)).map(|p| (p.x, p.y)));
    }
    if let Some((states, _)) = &eval.reference.rollout {
        pts.extend(states.iter().map(|s| (s[idx::X], s[idx::Y])));
    }
    if let Some(pdm) = &eval.reference.pdm_closed {
        pts.extend(pdm.trajectory_10hz.iter().map(|p| (p.x, p.y)));
    }
    Frame::new(&ego, pts)
}

/// The comfort signals exactly as the checks see them (smoothed, rounded), one per state.
fn signals_of(states: &[StateRow]) -> ComfortSignals {
    let h: Vec<f64> = states.iter().map(|s| s[idx::HEADING]).collect();
    let ax: Vec<f64> = states.iter().map(|s| s[idx::ACCELERATION_X]).collect();
    let ay: Vec<f64> = states.iter().map(|s| s[idx::ACCELERATION_Y]).collect();
    comfort::comfort_signals(&h, &ax, &ay, DT_S)
}
