//! Project tasks, run as `cargo xtask TASK` (the alias in `.cargo/config.toml`
//! builds in release mode, since the tasks are benchmarks).
//!
//! `cargo xtask bench [GROUP…]` times curvhop and its peers (ASE, scipy,
//! geomeTRIC, installed into a throwaway virtualenv under `target/`) in the
//! same run, prints a Markdown table per group and writes
//! `target/bench/GROUP.json`. `--system NAME` narrows the relax group to
//! the trial systems whose short name (`ra_valence`, `ra_gfnff`, `beta_au`,
//! `ch4_ag`) contains NAME; `--no-peers` leaves the peers out of the trial
//! tables.
//!
//! `cargo xtask bench-paper` runs the seed paper's tables and figures and
//! writes them beside the paper's numbers (`docs/paper`).
//!
//! `cargo xtask crash` kills a search with SIGKILL at seeded random
//! instants, resumes it each time and compares the end with an
//! uninterrupted run (see `crash.rs`).
//!
//! `cargo xtask fuzz [--seconds S]` runs every libFuzzer target of `fuzz/`
//! for S seconds and prints executions and findings.

mod bench;
mod crash;
mod dic;
mod fuzz;
mod internals;
mod ipi;
mod ipi_search;
mod neighbours;
mod paper;
mod potentials;
mod relax;
mod relax_search;
mod relax_trials;
mod search;
mod valence;
mod xtb;

use anyhow::{Result, bail};

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let task = args.next();
    let rest: Vec<String> = args.collect();
    match task.as_deref() {
        Some("bench") => bench::run(&rest),
        Some("bench-paper") => paper::run(&rest),
        Some("crash") => crash::run(&rest),
        Some("fuzz") => fuzz::run(&rest),
        Some(other) => bail!("unknown task `{other}`; tasks: bench, bench-paper, crash, fuzz"),
        None => {
            println!(
                "usage: cargo xtask bench [GROUP...] [--system NAME]... [--no-peers]   groups: {}\n       cargo xtask bench-paper [--help]\n       cargo xtask crash [--help]\n       cargo xtask fuzz [--seconds S] [--runs N] [TARGET...]",
                bench::group_names().join(", ")
            );
            Ok(())
        }
    }
}
