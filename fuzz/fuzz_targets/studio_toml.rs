//! `run --config` studio files: `StudioConfig::parse` of any text never panics, and an accepted config resolves
//! its paths, lists its gloves and makes the sink and character plans without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mocapd::cli::{Given, LiveCharacterArgs, SinkArgs};
use mocapd::cli::plan::StudioConfig;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(mut cfg) = StudioConfig::parse(&text) else {
        return;
    };
    cfg.resolve_paths(std::path::Path::new("/studio"));
    let _ = cfg.gloves();
    let _ = cfg.sinks_plan(&SinkArgs::default(), &Given::default());
    if let Some(v) = &cfg.sinks.vmc {
        assert!(v.rate.is_none_or(|r| r.is_finite() && r > 0.0 && r <= 1000.0));
    }
    let _ = cfg.character_plan(&LiveCharacterArgs::default());
});
