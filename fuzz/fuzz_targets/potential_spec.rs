//! `--potential SPEC`: `potentials::PotentialConfig::from_spec`, as the
//! program calls it. A SPEC it accepts for a model computed in process
//! (lj, morse, emt, valence) is built for a small structure, as the program
//! builds it; xtb and ipi are not started (foreign code, sockets).
#![no_main]

use libfuzzer_sys::fuzz_target;

use curvhop_potentials::PotentialConfig;

fuzz_target!(|data: &[u8]| {
    let Some(spec) = curvhop_fuzz::text(data) else {
        return;
    };
    let Ok(config) = PotentialConfig::from_spec(spec) else {
        return;
    };
    if matches!(config.kind(), "lj" | "morse" | "emt" | "valence") {
        let reference = curvhop_fuzz::reference();
        if let Ok(potential) = config.build(&reference) {
            let mut forces = vec![[0.0; 3]; reference.len()];
            let _ = potential.energy_forces(&reference, &mut forces);
        }
    }
});
