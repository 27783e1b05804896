//! `s2sim plan`: a planner's trajectories over scenes, written as a submission (the work is
//! `s2sim_eval::plan::plan_inputs`).

use s2sim_eval::plan::{navsim_submission_bytes, plan_inputs, PlanArgs};

/// Runs `s2sim plan`: `Ok(true)` when every scene was planned, `Ok(false)` when some were not (each reported on
/// stderr, recorded in the file's `failures` when the planner failed), `Err` on a run error.
pub fn run_plan(args: &PlanArgs) -> anyhow::Result<bool> {
    use anyhow::Context;
    let planner = planner::planner_with_options(
        &args.planner,
        &planner::PlannerOptions { checkpoint: args.checkpoint.clone(), device: None },
    )?;
    let inputs = s2sim_eval::inputs::collect(&args.paths);
    let bar = s2sim_eval::progress::Progress::new(inputs.len(), "planning", "files")?;
    let pool = s2sim_eval::run::thread_pool(args.threads)?;
    let run = pool.install(|| plan_inputs(&inputs, planner.as_ref(), &|| bar.inc()));
    bar.finish();
    let mut written = Vec::new();
    if let Some(out) = &args.out {
        s2sim_eval::report::write_atomic(out, &run.submission.to_json())
            .with_context(|| format!("writing {}", out.display()))?;
        written.push(out.display().to_string());
    }
    if let Some(out) = &args.navsim_submission {
        let bytes = navsim_submission_bytes(&run.submission).with_context(|| format!("writing {}", out.display()))?;
        s2sim_eval::report::write_atomic(out, &bytes).with_context(|| format!("writing {}", out.display()))?;
        written.push(out.display().to_string());
    }
    for p in &run.problems {
        eprintln!("error: {p}");
    }
    eprintln!(
        "{}: {} scenes planned, {} problems; wrote {}",
        planner.name(),
        run.planned,
        run.problems.len(),
        written.join(" and ")
    );
    Ok(run.problems.is_empty())
}
