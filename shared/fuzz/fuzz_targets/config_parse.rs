//! Every config file parser: arm files, control.toml (slave and master),
//! system.toml, merlin-link.toml and jr3.toml, each on raw bytes, its shipped
//! file with edits and TOML-like text. Never a panic; every refusal names the
//! file and the key or line.
#![no_main]

use std::path::{Path, PathBuf};

use libfuzzer_sys::fuzz_target;
use reflex_config::ConfigError;
use reflex_control::{MasterConfig, SlaveConfig};
use reflex_jr3::Jr3Config;
use reflex_kinematics::ArmSpec;
use reflex_merlin_proto::LinkConfig;
use reflex_runtime::config::SystemConfig;

const ARMS: [&str; 2] = [
    include_str!("../../../config/arms/merlin.toml"),
    include_str!("../../../config/arms/freflex.toml"),
];
const CONTROL: [&str; 1] = [include_str!("../../../config/control.toml")];
const SYSTEM: [&str; 1] = [include_str!("../../../config/system.toml")];
const LINK: [&str; 1] = [include_str!("../../../config/merlin-link.toml")];
const JR3: [&str; 1] = [include_str!("../../../config/jr3.toml")];

fn system_path() -> PathBuf {
    // Where it lies, so that the iceoryx2 file it names is read as in a run.
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/system.toml")
}

fuzz_target!(|data: &[u8]| {
    let Some((&parser, data)) = data.split_first() else {
        return;
    };
    match parser % 5 {
        0 => {
            let (_, text, m) = reflex_fuzz::text_input(data, &ARMS);
            let file = Path::new("config/arms/fuzz.toml");
            let result = ArmSpec::from_toml_str(&text, "config/arms/fuzz.toml");
            // `[lengths]` names lengths freely: a misspelt one is a new length.
            reflex_fuzz::check(file, &text, m.as_ref(), &["lengths"], result.as_ref().err());
        }
        1 => {
            let (_, text, m) = reflex_fuzz::text_input(data, &CONTROL);
            let file = Path::new("config/control.toml");
            let slave = SlaveConfig::from_toml_str(&text, file).err();
            let master = MasterConfig::from_toml_str(&text, file).err();
            for e in [&slave, &master].into_iter().flatten() {
                reflex_fuzz::check(file, &text, None, &[], Some(e));
            }
            let refused: Option<&ConfigError> = slave.as_ref().or(master.as_ref());
            reflex_fuzz::check(file, &text, m.as_ref(), &[], refused);
        }
        2 => {
            let (_, text, m) = reflex_fuzz::text_input(data, &SYSTEM);
            let file = system_path();
            let result = SystemConfig::from_toml_str(&file, &text);
            reflex_fuzz::check(&file, &text, m.as_ref(), &[], result.as_ref().err());
        }
        3 => {
            let (_, text, m) = reflex_fuzz::text_input(data, &LINK);
            let file = Path::new("config/merlin-link.toml");
            let result = LinkConfig::from_toml_str(&text, "config/merlin-link.toml");
            reflex_fuzz::check(file, &text, m.as_ref(), &[], result.as_ref().err());
        }
        _ => {
            let (_, text, m) = reflex_fuzz::text_input(data, &JR3);
            let file = Path::new("config/jr3.toml");
            let result = Jr3Config::from_toml_str(&text, "config/jr3.toml");
            reflex_fuzz::check(file, &text, m.as_ref(), &[], result.as_ref().err());
        }
    }
});
