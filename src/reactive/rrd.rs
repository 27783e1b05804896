//! Rerun recordings of stress episodes (`s2sim stress --rerun FILE.rrd`, features `reactive` and `viewer`).
//!
//! One recording per run (application id `s2sim`, as `view` / `score --rerun`); each episode is its own entity
//! subtree `/episodes/<env>/<cell>/<episode>/`, `<cell>` = `d<density>_a<aggressiveness>`, `<episode>` =
//! `e<index>_s<seed>`, on the timelines `step` (0.1 s steps from the episode start) and `sim_time` (seconds).
//! Entity layout: README "Reactive traffic", "Rerun recordings of episodes".
//!
//! Coordinates as in scene recordings ([`crate::viewer::rrd`]): metres from the ego's initial rear axle, y logged as
//! −(y − y₀) so the 2D view's +y-down convention keeps the map's orientation. Positions are in s2sim's frame
//! (highway-env's y and heading already mirrored).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::Context;
use rerun::{Color, LineStrips2D, Points2D, RecordingStream, Scalars, TextDocument};

use scorer::ego_box::EgoBox;
use sim::geometry::{Point, Quad};
use sim::map::Map;
use sim::state::idx;
use sim::DT_S;

use super::{summarize, Episode, EpisodeConfig, EGO, WINDOW_STEPS};
use crate::viewer::rrd::{entity_name, APP_ID, TIMELINE_STEP, TIMELINE_TIME};

const EGO_COLOR: [u8; 3] = [60, 130, 255];
const PLAN: [u8; 3] = [40, 220, 40];
const OTHER: [u8; 3] = [255, 170, 0];
const CRASHED: [u8; 3] = [255, 30, 30];
const COLLISION: [u8; 3] = [255, 30, 30];
const CONTACT: [u8; 3] = [255, 140, 140];
const OFF_ROAD: [u8; 3] = [255, 230, 0];
const TTC: [u8; 3] = [255, 110, 60];

fn color(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

/// The entity root of one episode: `episodes/<env>/d<density>_a<aggressiveness>/e<index>_s<seed>`.
pub fn episode_root(c: &EpisodeConfig, index: usize) -> String {
    format!(
        "episodes/{}/{}/{}",
        entity_name(&c.env),
        entity_name(&format!("d{}_a{}", c.density, c.aggressiveness)),
        entity_name(&format!("e{index}_s{}", c.seed))
    )
}

/// A recording of stress episodes streamed to an `.rrd` file.
pub struct EpisodeWriter {
    rec: RecordingStream,
    roots: Vec<String>,
}

impl EpisodeWriter {
    /// Creates (truncates) the file.
    pub fn create(path: &Path) -> anyhow::Result<EpisodeWriter> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let rec = rerun::RecordingStreamBuilder::new(APP_ID)
            .save(path)
            .with_context(|| format!("creating the recording {}", path.display()))?;
        Ok(EpisodeWriter { rec, roots: Vec::new() })
    }

    /// Logs one episode under [`episode_root`].
    pub fn log_episode(&mut self, c: &EpisodeConfig, index: usize, e: &Episode, planner: &str) -> anyhow::Result<()> {
        let root = episode_root(c, index);
        let s0 = &e.states[0];
        let logger = EpisodeLogger { rec: &self.rec, root: &root, x0: s0[idx::X], y0: s0[idx::Y], episode: e };
        let result = logger.log(c, planner);
        self.rec.reset_time();
        result.with_context(|| format!("logging episode {root}"))?;
        self.roots.push(root);
        Ok(())
    }

    /// Sends the layout (one tab per episode: the 2D view, the speed plot, the metrics) and flushes the file.
    /// Returns the number of episodes logged.
    pub fn finish(self) -> anyhow::Result<usize> {
        use rerun::blueprint::components::PanelState;
        use rerun::blueprint::{
            Blueprint, BlueprintActivation, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView,
            Tabs, TextDocumentView, TimePanel, TimeSeriesView, Vertical,
        };
        if !self.roots.is_empty() {
            let tabs: Vec<ContainerLike> = self
                .roots
                .iter()
                .map(|root| {
                    let name = root.trim_start_matches("episodes/").to_string();
                    Horizontal::new([
                        Spatial2DView::new(format!("{name}: episode")).with_origin(format!("/{root}/world")).into(),
                        Vertical::new([
                            TimeSeriesView::new("speed").with_origin(format!("/{root}/plots/speed")).into(),
                            TextDocumentView::new("metrics").with_origin(format!("/{root}/metrics")).into(),
                        ])
                        .with_row_shares([1.0, 2.0])
                        .into(),
                    ])
                    .with_column_shares([0.65, 0.35])
                    .with_name(name)
                    .into()
                })
                .collect();
            Blueprint::new(Tabs::new(tabs))
                .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
                .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
                .with_time_panel(TimePanel::new().with_timeline(TIMELINE_TIME))
                .send(&self.rec, BlueprintActivation { make_active: true, make_default: true })
                .context("sending the layout")?;
        }
        self.rec.flush_blocking().context("flushing the recording")?;
        Ok(self.roots.len())
    }
}

type Res = Result<(), rerun::RecordingStreamError>;

struct EpisodeLogger<'a> {
    rec: &'a RecordingStream,
    root: &'a str,
    x0: f64,
    y0: f64,
    episode: &'a Episode,
}

/// The metric events of an episode on its own step axis (windows overlap at the end; each event once).
#[derive(Default)]
struct Events {
    off_road: BTreeSet<usize>,
    /// step → (track, kind, at fault), one per track and step.
    collisions: BTreeMap<usize, BTreeMap<String, (String, bool)>>,
    ttc: BTreeSet<usize>,
}

impl Events {
    fn of(e: &Episode) -> Events {
        let mut ev = Events::default();
        for w in &e.windows {
            ev.off_road.extend(w.off_road_steps.iter().map(|k| w.start_step + k));
            for c in &w.collision_events {
                let at = ev.collisions.entry(w.start_step + c.step).or_default();
                let entry = at.entry(c.track.clone()).or_insert((c.kind.clone(), c.at_fault));
                entry.1 |= c.at_fault;
            }
            if let Some(k) = w.ttc_violation_step {
                ev.ttc.insert(w.start_step + k);
            }
        }
        ev
    }
}

impl EpisodeLogger<'_> {
    fn path(&self, sub: &str) -> String {
        format!("{}/{sub}", self.root)
    }

    fn p(&self, x: f64, y: f64) -> [f32; 2] {
        [(x - self.x0) as f32, (self.y0 - y) as f32]
    }

    fn pt(&self, p: &Point) -> [f32; 2] {
        self.p(p.x, p.y)
    }

    /// A box outline with a heading tick: centre → front middle → FL, RL, RR, FR → front middle.
    fn oriented_box(&self, quad: &Quad, center: &Point) -> Vec<[f32; 2]> {
        let [fl, rl, rr, fr] = quad.corners;
        let fm = Point::new((fl.x + fr.x) / 2.0, (fl.y + fr.y) / 2.0);
        vec![self.pt(center), self.pt(&fm), self.pt(&fl), self.pt(&rl), self.pt(&rr), self.pt(&fr), self.pt(&fm)]
    }

    fn set_time(&self, step: usize) {
        self.rec.set_time_sequence(TIMELINE_STEP, step as i64);
        self.rec.set_duration_secs(TIMELINE_TIME, step as f64 * DT_S);
    }

    fn log(&self, c: &EpisodeConfig, planner: &str) -> Res {
        let e = self.episode;
        let events = Events::of(e);
        self.rec.log_static(
            self.path("metrics"),
            &TextDocument::from_markdown(self.metrics_markdown(c, planner, &events)),
        )?;
        // The executed ego path (rear axle), whole episode.
        self.rec.log_static(
            self.path("world/ego_path"),
            &LineStrips2D::new([e.states.iter().map(|s| self.p(s[idx::X], s[idx::Y])).collect::<Vec<_>>()])
                .with_colors([color(EGO_COLOR)])
                .with_radii([0.05])
                .with_draw_order(6.0),
        )?;
        let maps: BTreeMap<usize, &Map> = e.window_maps.iter().map(|(s, m)| (*s, m)).collect();
        let centerlines: BTreeMap<usize, &Vec<Point>> =
            e.windows.iter().map(|w| (w.start_step, &w.centerline)).collect();
        let plans: BTreeMap<usize, &super::PlanRecord> = e.plans.iter().map(|p| (p.step, p)).collect();
        let failures: BTreeSet<usize> = e.plan_failure_steps.iter().copied().collect();
        for step in 0..e.states.len() {
            self.set_time(step);
            if let Some(map) = maps.get(&step) {
                self.log_map(map)?;
            }
            if let Some(line) = centerlines.get(&step) {
                self.rec.log(
                    self.path("world/map/route_centerline"),
                    &LineStrips2D::new([line.iter().map(|p| self.pt(p)).collect::<Vec<_>>()])
                        .with_colors([color([60, 200, 255])])
                        .with_radii([0.18])
                        .with_draw_order(4.0),
                )?;
            }
            if let Some(plan) = plans.get(&step) {
                self.log_plan(plan)?;
            }
            if failures.contains(&step) {
                self.rec.log(
                    self.path("world/events/plan_failure"),
                    &Points2D::new([self.p(e.states[step][idx::X], e.states[step][idx::Y])])
                        .with_colors([color([200, 0, 200])])
                        .with_radii([0.8])
                        .with_labels([format!("planner failed {:.1} s (previous plan kept)", step as f64 * DT_S)]),
                )?;
            }
            self.log_step(step, &events)?;
        }
        Ok(())
    }

    fn log_map(&self, map: &Map) -> Res {
        let mut lanes = Vec::new();
        let mut lane_ids = Vec::new();
        let mut outlines = Vec::new();
        let mut outline_ids = Vec::new();
        let mut route = Vec::new();
        for rb in &map.roadblocks {
            let mut ring: Vec<[f32; 2]> = rb.polygon.ring().iter().map(|p| self.pt(p)).collect();
            if let Some(&first) = ring.first() {
                ring.push(first);
            }
            outlines.push(ring);
            outline_ids.push(rb.id.clone());
            for lane in &rb.lanes {
                let line: Vec<[f32; 2]> = lane.baseline_points().iter().map(|p| self.pt(p)).collect();
                if map.route_roadblock_ids.contains(&rb.id) {
                    route.push(line.clone());
                }
                lanes.push(line);
                lane_ids.push(lane.id.clone());
            }
        }
        self.rec.log(
            self.path("world/map/roadblocks"),
            &LineStrips2D::new(outlines)
                .with_colors([color([130, 130, 130])])
                .with_radii([0.15])
                .with_labels(outline_ids)
                .with_show_labels(false)
                .with_draw_order(1.0),
        )?;
        self.rec.log(
            self.path("world/map/lanes"),
            &LineStrips2D::new(lanes)
                .with_colors([color([200, 200, 200])])
                .with_radii([0.06])
                .with_labels(lane_ids)
                .with_show_labels(false)
                .with_draw_order(2.0),
        )?;
        if route.is_empty() {
            self.rec.log(self.path("world/map/route_lanes"), &rerun::Clear::flat())
        } else {
            self.rec.log(
                self.path("world/map/route_lanes"),
                &LineStrips2D::new(route).with_colors([color([60, 200, 255])]).with_radii([0.1]).with_draw_order(3.0),
            )
        }
    }

    fn log_plan(&self, plan: &super::PlanRecord) -> Res {
        self.rec.log(
            self.path("world/plan/reference"),
            &LineStrips2D::new([plan.reference.iter().map(|p| self.p(p[0], p[1])).collect::<Vec<_>>()])
                .with_colors([color(PLAN)])
                .with_radii([0.1])
                .with_draw_order(7.0),
        )?;
        self.rec.log(
            self.path("world/plan/poses"),
            &Points2D::new(plan.poses.iter().map(|p| self.p(p.x, p.y)))
                .with_colors([color(PLAN)])
                .with_radii([0.25])
                .with_labels((1..=plan.poses.len()).map(|k| format!("{:.1} s", k as f64 * 0.5)))
                .with_show_labels(false)
                .with_draw_order(7.5),
        )
    }

    fn log_step(&self, step: usize, events: &Events) -> Res {
        let e = self.episode;
        let state = &e.states[step];
        let b = EgoBox::from_state(state, &EGO);
        self.rec.log(
            self.path("world/ego"),
            &LineStrips2D::new([self.oriented_box(&b.quad, &b.center)])
                .with_colors([color(EGO_COLOR)])
                .with_radii([0.12])
                .with_labels(["ego".to_string()])
                .with_draw_order(9.0),
        )?;
        if let Some(snap) = e.snapshots.get(step) {
            if snap.others.is_empty() {
                self.rec.log(self.path("world/vehicles"), &rerun::Clear::flat())?;
            } else {
                let boxes: Vec<Vec<[f32; 2]>> = snap
                    .others
                    .iter()
                    .map(|a| {
                        let c = Point::new(a.x, a.y);
                        self.oriented_box(&Quad::from_center(&c, a.heading, a.length, a.width), &c)
                    })
                    .collect();
                self.rec.log(
                    self.path("world/vehicles"),
                    &LineStrips2D::new(boxes)
                        .with_colors(snap.others.iter().map(|a| color(if a.crashed { CRASHED } else { OTHER })))
                        .with_labels(snap.others.iter().map(|a| format!("hw{}", a.id)))
                        .with_radii([0.08])
                        .with_draw_order(8.0),
                )?;
            }
        }
        self.rec.log(self.path("plots/speed"), &Scalars::new([state[idx::VELOCITY_X]]))?;
        let at = self.pt(&b.center);
        if events.off_road.contains(&step) {
            self.rec.log(
                self.path("world/events/off_road"),
                &Points2D::new([at])
                    .with_colors([color(OFF_ROAD)])
                    .with_radii([0.8])
                    .with_labels([format!("off road {:.1} s", step as f64 * DT_S)])
                    .with_draw_order(10.0),
            )?;
        } else if step > 0 && events.off_road.contains(&(step - 1)) {
            self.rec.log(self.path("world/events/off_road"), &rerun::Clear::flat())?;
        }
        if let Some(hits) = events.collisions.get(&step) {
            self.rec.log(
                self.path("world/events/collision"),
                &Points2D::new(hits.iter().map(|_| at))
                    .with_colors(hits.values().map(|(_, f)| color(if *f { COLLISION } else { CONTACT })))
                    .with_radii([1.2])
                    .with_labels(hits.iter().map(|(track, (kind, at_fault))| {
                        format!(
                            "{} {:.1} s: {kind} with {track}",
                            if *at_fault { "at-fault collision" } else { "collision (not at fault)" },
                            step as f64 * DT_S
                        )
                    }))
                    .with_draw_order(11.0),
            )?;
        }
        if events.ttc.contains(&step) {
            self.rec.log(
                self.path("world/events/ttc"),
                &Points2D::new([at])
                    .with_colors([color(TTC)])
                    .with_radii([1.0])
                    .with_labels([format!("TTC violated {:.1} s", step as f64 * DT_S)])
                    .with_draw_order(10.5),
            )?;
        }
        Ok(())
    }

    fn metrics_markdown(&self, c: &EpisodeConfig, planner: &str, events: &Events) -> String {
        use std::fmt::Write;
        let e = self.episode;
        let s = summarize(e);
        let mut m = String::new();
        let _ = writeln!(
            m,
            "# {} / {planner}\n\ndensity {}, aggressiveness {}, seed {}; {} steps ({:.1} s), replanning every {} steps\n",
            c.env,
            c.density,
            c.aggressiveness,
            c.seed,
            s.steps,
            s.steps as f64 * DT_S,
            c.replan_every
        );
        let _ = writeln!(
            m,
            "| NC | DAC | TTC | C | EP | **PDMS** | progress | at-fault / all collisions | highway-env crash |"
        );
        let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|");
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {:.3} | **{:.3}** | {:.1} m | {} / {} | {} |\n",
            s.nc,
            s.dac,
            s.ttc,
            s.comfort,
            s.ep,
            s.pdms,
            s.progress_m,
            s.at_fault_collisions,
            s.collisions,
            s.env_crashed
        );
        let _ = writeln!(m, "## Windows ({} steps each)\n", WINDOW_STEPS);
        let _ =
            writeln!(m, "| start | NC | DAC | TTC | C | EP | PDMS | raw progress |\n|---|---|---|---|---|---|---|---|");
        for w in &e.windows {
            let _ = writeln!(
                m,
                "| {:.1} s | {} | {} | {} | {} | {:.3} | {:.3} | {:.1} m |",
                w.start_step as f64 * DT_S,
                w.nc,
                w.dac,
                w.ttc,
                w.comfort,
                w.ep,
                w.pdms,
                w.raw_progress_m
            );
        }
        let _ = writeln!(m, "\n## Events\n");
        let secs = |v: &mut dyn Iterator<Item = usize>| {
            v.map(|k| format!("{:.1}", k as f64 * DT_S)).collect::<Vec<_>>().join(", ")
        };
        if events.off_road.is_empty() {
            let _ = writeln!(m, "- on the drivable area at every step");
        } else {
            let _ = writeln!(
                m,
                "- **off road** at {} steps: {} s",
                events.off_road.len(),
                secs(&mut events.off_road.iter().copied())
            );
        }
        for (step, hits) in &events.collisions {
            for (track, (kind, at_fault)) in hits {
                let what = if *at_fault { "**at-fault collision**" } else { "collision (not at fault)" };
                let _ = writeln!(m, "- {what} at {:.1} s: {kind} with `{track}`", *step as f64 * DT_S);
            }
        }
        if events.ttc.is_empty() {
            let _ = writeln!(m, "- TTC within bound");
        } else {
            let _ = writeln!(m, "- **TTC violated** at {} s", secs(&mut events.ttc.iter().copied()));
        }
        if !e.plan_failure_steps.is_empty() {
            let _ = writeln!(m, "- planner failed at {} s", secs(&mut e.plan_failure_steps.iter().copied()));
        }
        let _ = writeln!(
            m,
            "\nView frame: origin at the ego's initial rear axle ({:.3}, {:.3}) in s2sim's frame (highway-env's y \
             mirrored); logged y = −(y − y₀).",
            self.x0, self.y0
        );
        m
    }
}
