//! The reference cache: same scores with and without it, keyed on everything but the candidates.

use crate::common;

use s2sim::evaluate::evaluate_scene_cached;
use s2sim::reference_cache::{scene_key, ReferenceCache};
use sim::format::load_scenario;

#[test]
fn cached_reference_gives_identical_scores_and_invalidates_on_scene_changes() {
    let Some((dir, names)) = common::golden_cases() else { return };
    let cache_dir = std::env::temp_dir().join(format!("s2sim-cache-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&cache_dir);
    let cache = ReferenceCache::open(&cache_dir).expect("cache folder");
    for name in names.iter().filter(|n| n.starts_with("lead_vehicle")) {
        let scenario = load_scenario(&dir.join(format!("{name}.json"))).expect("loads");
        let fresh = evaluate_scene_cached(&scenario, None).expect("scores");
        let first = evaluate_scene_cached(&scenario, Some(&cache)).expect("scores");
        assert!(first.reference.rollout.is_some(), "{name}: first run computes PDM-Closed");
        let second = evaluate_scene_cached(&scenario, Some(&cache)).expect("scores");
        assert!(second.reference.rollout.is_none(), "{name}: second run reads the cache");
        for ev in [&first, &second] {
            assert_eq!(ev.candidates[0].score, fresh.candidates[0].score, "{name}");
        }

        // Candidates do not enter the key; the scene does.
        let key = scene_key(&scenario);
        let mut other_candidate = scenario.clone();
        other_candidate.candidates[0].trajectory.poses[0].x += 1.0;
        assert_eq!(scene_key(&other_candidate), key);
        let mut moved_ego = scenario.clone();
        moved_ego.ego.vx_mps += 0.1;
        assert_ne!(scene_key(&moved_ego), key);
        let mut moved_agent = scenario.clone();
        if let Some(b) = moved_agent.agents.frames[0].first_mut() {
            b.x += 0.01;
            assert_ne!(scene_key(&moved_agent), key);
        }

        // A corrupt entry is ignored (and rewritten).
        std::fs::write(cache_dir.join(format!("{key}.json")), b"{not json").unwrap();
        assert!(cache.get(&key).is_none());
        let again = evaluate_scene_cached(&scenario, Some(&cache)).expect("scores");
        assert!(again.reference.rollout.is_some());
        assert!(cache.get(&key).is_some());
    }
    let _ = std::fs::remove_dir_all(&cache_dir);
}
