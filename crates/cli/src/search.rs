//! `curvhop search CONFIG.toml`: run (or resume) a basin-hopping search.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use minima::classify::Molecules;
use search::config::Config;
use search::output::{Resumable, RunDirectory, find_checkpoint};
use search::{Observer, ObserverError, Search, StepRecord};

/// Run a basin-hopping search described by a TOML config file.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The config file (TOML: `structure`, `seed` and the tables `potential`, `search`, `relax`, `moves`, `duplicates`).
    pub config: PathBuf,
    /// Output directory (default: the config file's name without `.toml`, plus `-search`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Number of steps (overrides `[search] steps`).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed (overrides `seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Continue the search in the output directory from its checkpoint (without one, start it from the beginning).
    #[arg(long)]
    pub resume: bool,
    /// No progress bar or closing line on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Print the summary (summary.json's keys) as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The output directory for `config` when `--out` is not given.
pub fn default_out(config: &Path) -> PathBuf {
    let stem = config
        .file_stem()
        .map_or_else(|| "curvhop".into(), |s| s.to_string_lossy().into_owned());
    PathBuf::from(format!("{stem}-search"))
}

/// The progress bar on stderr: step, acceptance, unique minima, lowest energy, ETA.
struct Progress {
    bar: ProgressBar,
    /// When the message was last rebuilt.
    refreshed: Option<Instant>,
}

/// Least time between two rebuilds of the message: the summary it shows
/// walks all minima, and the terminal is not redrawn more often anyway.
const MESSAGE_INTERVAL: Duration = Duration::from_millis(200);

impl Progress {
    fn new(total: u64) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
        let style = ProgressStyle::with_template(
            "{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise} < {eta_precise}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar());
        bar.set_style(style);
        Self {
            bar,
            refreshed: None,
        }
    }
}

impl Observer for Progress {
    fn started(&mut self, search: &Search<'_>) -> Result<(), ObserverError> {
        self.bar.set_position(search.steps_done());
        self.bar.reset_eta();
        Ok(())
    }

    fn step(&mut self, _record: &StepRecord, search: &Search<'_>) -> Result<(), ObserverError> {
        self.bar.set_position(search.steps_done());
        if self
            .refreshed
            .is_some_and(|t| t.elapsed() < MESSAGE_INTERVAL)
        {
            return Ok(());
        }
        self.refreshed = Some(Instant::now());
        let summary = search.summary();
        // An i-PI server's clients: connected now, requeued evaluations.
        let engine = summary
            .engine
            .as_ref()
            .and_then(|e| {
                Some(format!(
                    "  clients {}  requeues {}",
                    e.get("clients_connected")?.as_u64()?,
                    e.get("requeues")?.as_u64()?
                ))
            })
            .unwrap_or_default();
        self.bar.set_message(format!(
            "accepted {:.0} %  {} minima  lowest {:.6}{engine}",
            100.0 * summary.acceptance_ratio,
            summary.unique_minima,
            summary.lowest_energy
        ));
        Ok(())
    }

    fn round(&mut self, search: &Search<'_>) -> Result<(), ObserverError> {
        self.bar.set_position(search.steps_done());
        Ok(())
    }

    fn finished(&mut self, _search: &Search<'_>) -> Result<(), ObserverError> {
        self.bar.finish_and_clear();
        Ok(())
    }
}

/// Keys of `[search]` that may change between a run and its resumption:
/// they change neither results nor the random streams.
const FREE_ON_RESUME: [&str; 5] = [
    "steps",
    "checkpoint_seconds",
    "checkpoint_steps",
    "max_worker_deaths",
    "max_engine_failures",
];

/// `context` without the keys that may change on resume (also in checkpoints
/// written before a key existed).
fn comparable(mut context: serde_json::Value) -> serde_json::Value {
    if let Some(search) = context.get_mut("search").and_then(|s| s.as_object_mut()) {
        for key in FREE_ON_RESUME {
            search.remove(key);
        }
    }
    // [relax] keys added later (e.g. `fallback`) have serde defaults: read
    // through RelaxOptions, a checkpoint written before them says what a
    // config that leaves them out says now.
    if let Some(relax) = context.get_mut("relax")
        && let Ok(options) = serde_json::from_value::<relax::RelaxOptions>(relax.clone())
        && let Ok(filled) = serde_json::to_value(options)
    {
        *relax = filled;
    }
    context
}

/// The resolved config, less what may change between a run and its resumption.
fn context(config: &Config) -> Result<serde_json::Value> {
    Ok(comparable(serde_json::to_value(config)?))
}

/// The keys where two contexts differ, e.g. `search.kT`.
fn differences(a: &serde_json::Value, b: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for key in keys {
                let name = if prefix.is_empty() {
                    key.clone()
                } else {
                    format!("{prefix}.{key}")
                };
                match (x.get(key), y.get(key)) {
                    (Some(p), Some(q)) => differences(p, q, &name, out),
                    _ => out.push(name),
                }
            }
        }
        _ if a != b => out.push(prefix.to_string()),
        _ => {}
    }
}

/// Set by the first Ctrl-C (SIGINT), SIGTERM or SIGHUP: the search stops
/// after its round, writes its outputs and checkpoint and ends the model
/// (an i-PI server sends its clients EXIT and removes its socket).
static STOP: AtomicBool = AtomicBool::new(false);

/// Make SIGINT, SIGTERM and SIGHUP stop the search between rounds (the
/// `ctrlc` crate's `termination` feature); a second one ends the program at
/// once, as a kill would (the last checkpoint stays, `--resume` continues).
fn stop_on_signals() {
    // Fails only if a handler is set already (a second search in this process): keep that one.
    let _ = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!(
            "curvhop: stopping after this round, with a checkpoint (Ctrl-C or SIGTERM again to stop at once)"
        );
    });
}

/// Run `curvhop search`.
pub fn run(args: Args) -> Result<()> {
    let mut config = Config::read(&args.config)?;
    if let Some(steps) = args.steps {
        config.search.steps = steps;
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    let structure_path = config.structure_path(&args.config);
    let structure = atoms::io::read_first(&structure_path)?;
    let potential = config
        .potential
        .build_with(&structure, Some(&crate::worker::command()?))
        .with_context(|| format!("{}: [potential]", args.config.display()))?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&args.config));
    let context = context(&config)?;
    let mut movers = config.movers(&structure).context("[moves]")?;
    let molecules_for = |reference: &atoms::Structure| -> Result<Molecules> {
        config
            .molecules(reference)
            .with_context(|| format!("{}: [search] molecules", args.config.display()))
    };
    // The checkpoint is the input of --resume: failing to read it is an
    // input error (exit code 1), not an output failure. A directory without
    // one (missing, empty, or left by a run killed before its first commit)
    // has nothing to resume: the search starts from the beginning, as a new
    // one in that directory would (same checks, same files).
    let found = if args.resume {
        Some(find_checkpoint(&out).map_err(|error| anyhow::anyhow!("{error}"))?)
    } else {
        None
    };
    let (mut search, nothing) = if let Some(Resumable::Checkpoint(checkpoint)) = found {
        let checkpoint = *checkpoint;
        let mut changed = Vec::new();
        differences(
            &comparable(checkpoint.context.clone()),
            &context,
            "",
            &mut changed,
        );
        if !changed.is_empty() {
            bail!(
                "{}: the config differs from the one {} was started with, at {} (only steps may change on --resume)",
                args.config.display(),
                out.display(),
                changed.join(", ")
            );
        }
        let molecules = molecules_for(&checkpoint.reference)?;
        (
            config.resume(potential.as_ref(), checkpoint, molecules)?,
            None,
        )
    } else {
        let molecules = molecules_for(&structure)?;
        let mut search =
            config.search(potential.as_ref(), structure.clone(), molecules, context)?;
        let nothing = match found {
            Some(Resumable::Nothing(nothing)) => {
                search.set_resume_skipped(nothing.reason);
                Some(nothing)
            }
            _ => None,
        };
        (search, nothing)
    };
    let resume = args.resume && nothing.is_none();
    let mut directory = RunDirectory::open(&out, resume, config.search.group_commit())?;
    if let Some(nothing) = &nothing {
        // Said once the directory is ours (locked, still no checkpoint): a
        // run live in it was refused above with its own error.
        eprintln!("curvhop: {nothing}");
    }
    let show = !args.quiet && std::io::stderr().is_terminal();
    let mut progress = Progress::new(config.search.steps);
    stop_on_signals();
    let stop = &STOP;
    {
        let mut observers: Vec<&mut dyn Observer> = vec![&mut directory];
        if show {
            observers.push(&mut progress);
        }
        search
            .run(&mut movers, &mut observers, stop)
            .with_context(|| format!("search in {}", out.display()))?;
    }
    let summary = search.summary();
    if args.json {
        crate::print_stdout(&(serde_json::to_string_pretty(&summary)? + "\n"))?;
    }
    if stop.load(Ordering::SeqCst) && !search.is_done() {
        eprintln!(
            "curvhop: stopped after {} of {} steps, checkpoint written; continue with: curvhop search {} --out {} --resume",
            search.steps_done(),
            config.search.steps,
            args.config.display(),
            out.display()
        );
    }
    if !args.quiet {
        eprintln!(
            "curvhop: {} steps, {} unique minima ({} intact), lowest {:.6} — {}",
            summary.steps,
            summary.unique_minima,
            summary.unique_intact_minima,
            summary.lowest_energy,
            out.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_from_before_the_relax_fallback_compares_equal() {
        let now = serde_json::json!({"relax": serde_json::to_value(relax::RelaxOptions::default()).unwrap_or_default()});
        let mut old = now.clone();
        if let Some(relax) = old.get_mut("relax").and_then(|r| r.as_object_mut()) {
            relax.remove("fallback");
        }
        assert_ne!(old, now);
        let mut changed = Vec::new();
        differences(&comparable(old), &comparable(now), "", &mut changed);
        assert!(changed.is_empty(), "{changed:?}");
    }
}
