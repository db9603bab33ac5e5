//! `manifest.json` on arbitrary text: an error naming the file and field, or a manifest whose
//! episodes are listed once each and whose parts lie inside the dataset's `data/` folder.
#![no_main]
use std::collections::BTreeSet;
use std::path::{Component, Path};

use cassette_data::dataset::manifest::Manifest;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(m) = Manifest::parse(&text, Path::new("fuzz/manifest.json")) else { return };
    let mut ids = BTreeSet::new();
    for e in &m.episodes {
        assert!(ids.insert(e.episode_id), "episode {} accepted twice", e.episode_id);
        assert!(
            Path::new(&e.part).components().all(|c| matches!(c, Component::Normal(_))),
            "part {:?} accepted",
            e.part
        );
    }
    let _ = cassette_data::dataset::schema::arrow_schema(&m.spec);
});
