//! `s2sim bench`: the cost of each stage, measured on real scenario files, single-threaded.
//!
//! Stages: *load* (parse + validate JSON), *load from the prepared-scene cache* (the file's key, the entry decoded
//! and validated), *prepare* (route correction, centerline, drivable map, observation),
//! *rollout* (interpolate + LQR + bicycle model + all metrics, per trajectory), *PDM-Closed reference*. Each
//! stage's time is the median over iterations of its mean over the scenes; the rollout and PDM-Closed are also
//! timed scene by scene (each scene's fastest iteration), reported as the median and the worst over the scenes.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use scorer::score_simulated;
use sim::prepare::prepare;

use crate::evaluate::simulate_trajectory;
use crate::inputs::{collect, Input};
use crate::scene_cache::{self, CachedScene};

pub struct BenchOptions {
    pub paths: Vec<PathBuf>,
    pub iterations: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

/// Runs the benchmark and returns a Markdown report.
pub fn run_bench(opts: &BenchOptions) -> anyhow::Result<String> {
    let mut files = Vec::new();
    for input in collect(&opts.paths) {
        match input {
            Input::File(p) => files.push(p),
            Input::Problem { path, error } => bail!("{}: {error}", path.display()),
        }
    }
    let mut raw = Vec::new();
    for f in &files {
        raw.push(std::fs::read(f).with_context(|| format!("reading {}", f.display()))?);
    }
    let scenarios: Vec<_> = files
        .iter()
        .zip(&raw)
        .map(|(f, bytes)| sim::format::parse_scenario(bytes).with_context(|| format!("{}", f.display())))
        .collect::<anyhow::Result<_>>()?;
    let n_traj: usize = scenarios.iter().map(|s| s.candidates.len()).sum();
    // Each file's prepared-scene cache entry, as `prepare --cache` writes it (in memory: file reads are not timed
    // in either load stage).
    let entries: Vec<Vec<u8>> = raw
        .iter()
        .zip(&scenarios)
        .map(|(bytes, s)| {
            let parts = sim::prepare::prepare_with_parts(s).ok().map(|(_, parts)| parts);
            let scene =
                CachedScene::new(sim::format::parse_raw(bytes)?, crate::reference_cache::scene_key(s), parts, None);
            scene_cache::encode(&[scene]).map_err(|e| anyhow::anyhow!("{e}"))
        })
        .collect::<anyhow::Result<_>>()?;
    // PDM-Closed as every scene's reference, set once (the cache entries above are made; preparing, simulating and
    // scoring a candidate do not read the reference mode).
    let mut scenarios = scenarios;
    for s in &mut scenarios {
        s.reference = sim::scenario::Reference::PdmClosed;
    }
    let iters = opts.iterations.max(1);
    // Per scene, its fastest iteration: µs per trajectory of its candidates, µs of its PDM-Closed reference.
    let mut roll_scene_us = vec![f64::INFINITY; scenarios.len()];
    let mut warm_scene_us = vec![f64::INFINITY; scenarios.len()];
    let mut warm_us = Vec::new();
    let mut pdm_scene_us = vec![f64::INFINITY; scenarios.len()];
    let (mut load_us, mut cached_us, mut prep_us, mut roll_us, mut sim_us, mut pdm_us) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut checksum = 0.0;
    for _ in 0..iters {
        let t = Instant::now();
        for bytes in &raw {
            let s = sim::format::parse_scenario(bytes).ok();
            checksum += s.map(|s| s.candidates.len() as f64).unwrap_or(0.0);
        }
        load_us.push(t.elapsed().as_secs_f64() * 1e6 / scenarios.len() as f64);

        let t = Instant::now();
        for (bytes, entry) in raw.iter().zip(&entries) {
            checksum += scene_cache::file_key(scene_cache::FileKind::Json, bytes).len() as f64;
            let s = scene_cache::decode(entry).ok();
            checksum += s.map(|s| s[0].scenario.candidates.len() as f64).unwrap_or(0.0);
        }
        cached_us.push(t.elapsed().as_secs_f64() * 1e6 / scenarios.len() as f64);

        let t = Instant::now();
        let prepared: Vec<_> = scenarios.iter().map(|s| prepare(s).ok()).collect();
        prep_us.push(t.elapsed().as_secs_f64() * 1e6 / scenarios.len() as f64);

        // The candidates on the freshly prepared scenes: each scene's first rollouts (no shared structure built).
        let t = Instant::now();
        checksum += time_candidates(&scenarios, &prepared, &mut roll_scene_us);
        roll_us.push(t.elapsed().as_secs_f64() * 1e6 / n_traj.max(1) as f64);

        // Each scene's reference, then at once its candidates, as `score` runs them: the scene's map, boxes and
        // observation index (built by the reference's 16 rollouts) are still in the caches.
        let (mut pdm_total_us, mut warm_total_us) = (0.0, 0.0);
        for (i, (s, p)) in scenarios.iter().zip(&prepared).enumerate() {
            let Some(p) = p else { continue };
            let t_scene = Instant::now();
            let Ok(ctx) = crate::evaluate::scene_context(s, p) else { continue };
            let Ok(r) = crate::evaluate::compute_reference(s, p, &ctx) else { continue };
            checksum += r.weighted_progress_m;
            let us = t_scene.elapsed().as_secs_f64() * 1e6;
            pdm_scene_us[i] = pdm_scene_us[i].min(us);
            pdm_total_us += us;
            let (us, sum) = time_scene_candidates(s, &ctx, &mut warm_scene_us[i]);
            warm_total_us += us;
            checksum += sum;
        }
        pdm_us.push(pdm_total_us / scenarios.len() as f64);
        warm_us.push(warm_total_us / n_traj.max(1) as f64);

        let t = Instant::now();
        for s in &scenarios {
            for c in &s.candidates {
                checksum += simulate_trajectory(s, &c.trajectory).1.states().len() as f64;
            }
        }
        sim_us.push(t.elapsed().as_secs_f64() * 1e6 / n_traj.max(1) as f64);
    }
    let (l, lc, p) = (median(load_us), median(cached_us), median(prep_us));
    let (r, sm, pc, rw_mean) = (median(roll_us), median(sim_us), median(pdm_us), median(warm_us));
    let mut out = String::new();
    out.push_str(&format!(
        "s2sim bench: {} scenes, {} trajectories, {} iterations, 1 thread (checksum {checksum:.3})\n\n",
        scenarios.len(),
        n_traj,
        iters
    ));
    out.push_str("| stage | µs (median) | per |\n|---|---:|---|\n");
    out.push_str(&format!("| load (parse + validate) | {l:.1} | scene |\n"));
    out.push_str(&format!("| load from the prepared-scene cache (file key, decode, validate) | {lc:.1} | scene |\n"));
    out.push_str(&format!("| prepare (route, centerline, drivable map, observation) | {p:.1} | scene |\n"));
    out.push_str(&format!("| simulate + score | {r:.1} | trajectory |\n"));
    out.push_str(&format!("| of which simulate (interpolate, LQR, bicycle) | {sm:.1} | trajectory |\n"));
    out.push_str(&format!(
        "| simulate + score, right after the scene's reference (as in `score`) | {rw_mean:.1} | trajectory |\n"
    ));
    out.push_str(&format!(
        "| PDM-Closed reference (15 proposals: IDM, simulate, score; then its own rollout) | {pc:.1} | scene |\n"
    ));
    // Over the scenes (each at its fastest iteration): the median and the worst.
    let spread = |v: &[f64]| {
        let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        let worst = v.iter().copied().fold(f64::NAN, f64::max);
        (v.len(), median(v), worst)
    };
    let (nr, rm, rw) = spread(&roll_scene_us);
    let (nw, wm, ww) = spread(&warm_scene_us);
    let (np, pm, pw) = spread(&pdm_scene_us);
    out.push_str(&format!(
        "\nPer scene (each scene's fastest iteration), median and worst over the scenes:\n\n\
         | | scenes | median µs | worst µs |\n|---|---:|---:|---:|\n\
         | simulate + score, per trajectory | {nr} | {rm:.1} | {rw:.1} |\n\
         | simulate + score, per trajectory, right after the reference | {nw} | {wm:.1} | {ww:.1} |\n\
         | PDM-Closed reference | {np} | {pm:.1} | {pw:.1} |\n"
    ));
    out.push_str(&format!(
        "\nMetric-cache equivalent (prepare + PDM-Closed): {:.1} µs per scene; the original spends 140–310 ms ({:.0}× at 140 ms).\n",
        p + pc,
        140_000.0 / (p + pc)
    ));
    out.push_str(&format!(
        "\nA NAVSIM-style scene (prepare + 2 rollouts): {:.1} µs; the original needs 20–40 ms to simulate and score 2 \
         proposals and > 100 ms to prepare (spec, anchors): {:.0}× faster on scoring, {:.0}× on preparation.\n",
        p + 2.0 * r,
        20_000.0 / (2.0 * r),
        100_000.0 / p
    ));
    Ok(out)
}

/// Simulates and scores every scene's candidates on its prepared scene; per scene, keeps the fastest µs per
/// trajectory in `per_scene_us`. Returns a checksum of the results.
fn time_candidates(
    scenarios: &[sim::scenario::Scenario],
    prepared: &[Option<sim::prepare::PreparedScene>],
    per_scene_us: &mut [f64],
) -> f64 {
    let mut checksum = 0.0;
    for (i, (s, p)) in scenarios.iter().zip(prepared).enumerate() {
        let Some(p) = p else { continue };
        let Ok(ctx) = crate::evaluate::scene_context(s, p) else { continue };
        checksum += time_scene_candidates(s, &ctx, &mut per_scene_us[i]).1;
    }
    checksum
}

/// Simulates and scores one scene's candidates; keeps the fastest µs per trajectory in `fastest_us`. Returns the
/// µs they took together and a checksum of the results.
fn time_scene_candidates(s: &sim::scenario::Scenario, ctx: &scorer::SceneContext, fastest_us: &mut f64) -> (f64, f64) {
    let mut checksum = 0.0;
    let t_scene = Instant::now();
    for c in &s.candidates {
        let (_, rollout) = simulate_trajectory(s, &c.trajectory);
        checksum += score_simulated(ctx, &rollout).raw_progress_m;
    }
    let us = t_scene.elapsed().as_secs_f64() * 1e6;
    if !s.candidates.is_empty() {
        *fastest_us = fastest_us.min(us / s.candidates.len() as f64);
    }
    (us, checksum)
}
