//! A search directory as `--resume` and `analyze` read it:
//! `checkpoint.json`, `steps.jsonl`, `summary.json` and `minima.jsonl`,
//! given as one input whose parts are separated by NUL bytes (missing parts
//! are empty files).
//!
//! The first byte chooses the reader: even runs `curvhop analyze DIR`
//! (`cli::analyze::run`: `search::report::SearchDirectory::read`, the
//! molecules, the plots); odd runs `curvhop search --resume` on a
//! three-step Lennard-Jones config (`cli::search::run`: `read_checkpoint`,
//! the context check, `Search::resume`, the remaining steps and outputs).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

/// The config the resume mode continues (also the one `cargo xtask fuzz`
/// runs for the seed): LJ3, three steps in all, so a checkpoint with fewer
/// steps done runs at most three short steps.
const CONFIG: &str = include_str!("../resume/lj3.toml");
/// Its structure.
const LJ3: &str = include_str!("../resume/lj3.xyz");

fn write(path: &Path, bytes: &[u8]) {
    if let Err(error) = std::fs::write(path, bytes) {
        panic!("cannot write the fuzz input {}: {error}", path.display());
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let mut parts = rest.splitn(4, |&b| b == 0);
    let checkpoint = parts.next().unwrap_or_default();
    let steps = parts.next().unwrap_or_default();
    let summary = parts.next().unwrap_or_default();
    let minima = parts.next().unwrap_or_default();

    let scratch = curvhop_fuzz::scratch_dir();
    let dir = scratch.join("run");
    // Outputs of the previous input (report, plots, minima) must not be read.
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(error) = std::fs::create_dir_all(&dir) {
        panic!("cannot make {}: {error}", dir.display());
    }
    write(&dir.join("checkpoint.json"), checkpoint);
    write(&dir.join("steps.jsonl"), steps);
    write(&dir.join("summary.json"), summary);
    write(&dir.join("minima.jsonl"), minima);

    if mode % 2 == 0 {
        let _ = curvhop_cli::analyze::run(curvhop_cli::analyze::Args {
            dir,
            anchor: None,
            json: false,
        });
    } else {
        let config = scratch.join("lj3.toml");
        write(&config, CONFIG.as_bytes());
        write(&scratch.join("lj3.xyz"), LJ3.as_bytes());
        let _ = curvhop_cli::search::run(curvhop_cli::search::Args {
            config,
            out: Some(dir),
            steps: None,
            seed: None,
            resume: true,
            quiet: true,
            json: false,
        });
    }
});
