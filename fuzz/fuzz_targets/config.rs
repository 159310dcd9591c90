//! The TOML config: `search::config::Config::parse` (`curvhop search`) and
//! `search::config::from_toml` into the `[potential]` and `[relax]` tables
//! (`--config FILE` of energy and relax), both through `from_toml`. A config
//! that parses is set up against a small structure as the program sets it
//! up: its molecules, its trial moves and, for models computed in process,
//! its potential and one energy.
#![no_main]

use libfuzzer_sys::fuzz_target;

use curvhop_potentials::PotentialConfig;
use curvhop_search::config::{Config, ModelTables, from_toml};

/// Models computed in this process: xtb (foreign code) and ipi (a socket
/// server waiting for a client) are not started by the fuzzer.
fn in_process(config: &PotentialConfig) -> bool {
    match config {
        PotentialConfig::Composite(composite) => {
            composite.parts.iter().all(|part| in_process(&part.model))
        }
        other => matches!(other.kind(), "lj" | "morse" | "emt" | "valence"),
    }
}

fn energy(config: &PotentialConfig) {
    if !in_process(config) {
        return;
    }
    let reference = curvhop_fuzz::reference();
    if let Ok(potential) = config.build(&reference) {
        let mut forces = vec![[0.0; 3]; reference.len()];
        let _ = potential.energy_forces(&reference, &mut forces);
    }
}

fuzz_target!(|data: &[u8]| {
    let Some(text) = curvhop_fuzz::text(data) else {
        return;
    };
    if let Ok(tables) = from_toml::<ModelTables>(text, "fuzz.toml") {
        if let Some(potential) = &tables.potential {
            energy(potential);
        }
    }
    let Ok(config) = Config::parse(text, "fuzz.toml") else {
        return;
    };
    let reference = curvhop_fuzz::reference();
    let _ = config.molecules(&reference);
    let _ = config.movers(&reference);
    energy(&config.potential);
});
