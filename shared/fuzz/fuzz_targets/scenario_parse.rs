//! Scenario files: raw bytes, shipped scenarios with edits, TOML-like text.
//! Never a panic; every refusal names the file and the key or line.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use reflex_scenario::Scenario;

const SHIPPED: [&str; 9] = [
    include_str!("../../../config/scenarios/force-hold.toml"),
    include_str!("../../../config/scenarios/free-motion.toml"),
    include_str!("../../../config/scenarios/joint-limit.toml"),
    include_str!("../../../config/scenarios/let-go.toml"),
    include_str!("../../../config/scenarios/singularity.toml"),
    include_str!("../../../config/scenarios/teleop-deadman.toml"),
    include_str!("../../../config/scenarios/teleop-pose.toml"),
    include_str!("../../../config/scenarios/teleop-wall.toml"),
    include_str!("../../../config/scenarios/wall-contact.toml"),
];

fuzz_target!(|data: &[u8]| {
    let (_, text, mutant) = reflex_fuzz::text_input(data, &SHIPPED);
    let file = Path::new("config/scenarios/fuzz.toml");
    let result = Scenario::from_toml_str(&text, file);
    reflex_fuzz::check(file, &text, mutant.as_ref(), &[], result.as_ref().err());
});
