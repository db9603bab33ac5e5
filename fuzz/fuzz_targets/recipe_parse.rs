//! Collector and converter recipes on arbitrary text: parsing returns an error naming the key, or a
//! recipe whose every implied size is bounded, so planning it never aborts on allocation.
#![no_main]
use std::path::Path;

use cassette::collect::plan;
use cassette::collect::recipe::Recipe;
use cassette::convert::recipe::ConvertRecipe;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let path = Path::new("fuzz.toml");
    if let Ok(r) = Recipe::parse(&text, path) {
        // Apex timing; a tiny phase_add gives long cycles, which `recipe_plans` refuses first.
        let timing = plan::Timing { control_dt: 0.03, sim_dt: 0.0005, cycle_steps: 14 };
        if plan::episode_steps(&r, timing) <= plan::MAX_EPISODE_STEPS {
            let plans = plan::plans(&r, timing);
            assert!(plans.len() <= cassette::collect::recipe::MAX_EPISODES);
        }
    }
    if let Ok(cassette::collect::recipe::CollectRecipe::Env(r)) =
        cassette::collect::recipe::CollectRecipe::parse(&text, path)
    {
        assert!(r.chunk_starts().len() <= cassette::collect::env_recipe::MAX_RUN_STEPS);
    }
    let _ = ConvertRecipe::parse(path, &text);
});
