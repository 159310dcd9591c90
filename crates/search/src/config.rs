//! The search's TOML configuration file, with errors that name the key and line.
//!
//! ```toml
//! structure = "ch4_ag111.extxyz"   # relative to the config file
//! seed = 1
//!
//! [potential]                      # potentials::config::PotentialConfig
//! kind = "emt"
//!
//! [search]
//! steps = 300
//! temperature = 300.0              # K; or kT = 0.8 in the model's energy unit
//! acceptance = "lowest"            # against the lowest minimum (the seed's rule) or "current"
//! walkers = 1
//! max_worker_deaths = 5            # stop after the model's worker died in 5 steps in a row
//! max_engine_failures = 20         # stop after the model failed (error, NaN, panic) in 20 steps in a row
//!
//! [relax]                          # relax::RelaxOptions
//! fmax = 0.025
//!
//! [moves]
//! coords = "cdic"                # curvhop_search::moves::MoveOptions
//! step_width = 1.25
//!
//! [duplicates]                     # minima::store::DuplicateOptions
//! polish_fmax = 0.0003             # eV/Å: relax on to this before comparing
//! rmsd_tolerance = 0.125           # Å, all molecule atoms, molecules
//! energy_tolerance = 0.001         # eV
//! ```
//!
//! TOML (via the `toml` crate) because it is what lumol and Cargo users
//! know, it has comments, and its parser reports byte spans, so a misspelt
//! key becomes `file:line: unknown key …; did you mean …`.

use std::path::{Path, PathBuf};

use potentials::config::PotentialConfig;
use serde::{Deserialize, Serialize};

pub use crate::basin::{Acceptance, Dissociation, NewContacts};
use crate::basin::{BasinSettings, Checkpoint, Search, SearchError};
use crate::moves::{MoveCoordinates, MoveError, MoveOptions, TrialMove, build_move};
use atoms::{Selection, Structure};
use minima::classify::{ClassifyError, Molecules};
use minima::store::DuplicateOptions;
use potentials::Potential;
use relax::RelaxOptions;

/// Boltzmann's constant in eV/K (CODATA 2018).
pub const BOLTZMANN_EV_PER_K: f64 = 8.617_333_262e-5;

/// A config file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The file is not valid TOML or a key is unknown or of the wrong type.
    #[error("{file}:{line}:{column}: {message}")]
    Syntax {
        /// The config file.
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong, with a suggestion where one helps.
        message: String,
    },
    /// A key has a value outside its range.
    #[error("{file}:{line}: `{key}` = {value}: expected {expected}")]
    Invalid {
        /// The config file.
        file: String,
        /// 1-based line of the key (0 when it is a default).
        line: usize,
        /// The key, with its table, e.g. `search.walkers`.
        key: String,
        /// The value given.
        value: String,
        /// What is allowed.
        expected: String,
    },
    /// The `[moves]` table's settings do not fit together.
    #[error("{file}:{line}: [moves]: {message}")]
    Moves {
        /// The config file.
        file: String,
        /// 1-based line of the `[moves]` header.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The file cannot be read.
    #[error("cannot read config {file}: {message}")]
    Read {
        /// The config file.
        file: String,
        /// The operating system's message.
        message: String,
    },
}

/// The `[search]` table: the basin-hopping settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchOptions {
    /// Basin-hopping steps over all walkers (trial moves, the start not counted).
    pub steps: u64,
    /// Metropolis temperature in K (for models in eV); ignored when `kT` is set.
    pub temperature: f64,
    /// Metropolis k_B·T directly in the model's energy unit (for reduced units, e.g. LJ).
    #[serde(rename = "kT", skip_serializing_if = "Option::is_none")]
    pub kt: Option<f64>,
    /// Compare with the lowest minimum found (the seed's rule) or the current one.
    pub acceptance: Acceptance,
    /// Independent chains run side by side, seeds derived from the one seed.
    pub walkers: usize,
    /// Reject trials whose molecular bonds changed before relaxing them
    /// (default: on for curvilinear moves, off for Cartesian ones).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dissociation_check: Option<bool>,
    /// May a walker move to a dissociated minimum? (default: only when the
    /// dissociation check is off, so a checked search stays on intact molecules).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accept_dissociated: Option<bool>,
    /// With the dissociation check: `"relax"` a displaced trial whose only
    /// change is a new contact between molecule atoms (default) or
    /// `"reject"` it as a dissociation.
    pub new_contacts: NewContacts,
    /// With the dissociation check: `"bonds"` (default) calls a trial with a
    /// broken molecular bond dissociated (and one with a new contact, as
    /// `new_contacts` says), `"fragments"` only a trial whose molecule fell
    /// into fragments (the seed paper's dissociation rule; `new_contacts` is
    /// then moot).
    pub dissociation: Dissociation,
    /// The molecules (atom selections, the grammar of [`atoms::selection`]); default: the bonded fragments of
    /// H, B, C, N, O, F, Si, P, S, Cl, As, Se, Br, Te, I atoms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub molecules: Option<Vec<Selection>>,
    /// Bonds: closer than the sum of covalent radii plus this (Å; the seed's 0.5).
    pub bond_tolerance: f64,
    /// Group commit: longest time in seconds between two checkpoints, each
    /// also syncing the buffered steps log (also at the end and on a clean
    /// stop); a crash costs at most this much of the run, recomputed on resume.
    pub checkpoint_seconds: f64,
    /// Stop (after writing the checkpoint) when the model's worker process
    /// died in this many consecutive steps; 0: never stop for that.
    pub max_worker_deaths: u32,
    /// Stop (after writing the checkpoint) when the model failed (an engine
    /// error, a NaN energy or force, a worker death or timeout, a panic) in
    /// this many consecutive steps; 0: never stop for that.
    pub max_engine_failures: u32,
    /// Group commit: most steps between two checkpoints.
    pub checkpoint_steps: u64,
}

impl Default for SearchOptions {
    fn default() -> Self {
        Self {
            steps: 100,
            temperature: 300.0,
            kt: None,
            acceptance: Acceptance::Lowest,
            walkers: 1,
            dissociation_check: None,
            accept_dissociated: None,
            new_contacts: NewContacts::Relax,
            dissociation: Dissociation::Bonds,
            molecules: None,
            bond_tolerance: 0.5,
            checkpoint_seconds: 10.0,
            max_worker_deaths: crate::basin::DEFAULT_MAX_WORKER_DEATHS,
            max_engine_failures: crate::faults::DEFAULT_MAX_ENGINE_FAILURES,
            checkpoint_steps: 10_000,
        }
    }
}

impl SearchOptions {
    /// k_B·T in the model's energy unit: `kT` if given, else k_B × temperature (eV).
    pub fn kt(&self) -> f64 {
        self.kt.unwrap_or(BOLTZMANN_EV_PER_K * self.temperature)
    }

    /// When steps and checkpoint are made durable together.
    pub fn group_commit(&self) -> crate::output::GroupCommit {
        crate::output::GroupCommit {
            seconds: self.checkpoint_seconds,
            steps: self.checkpoint_steps,
        }
    }
}

/// The relaxation settings a search uses by default: the optimizer's own
/// defaults (L-BFGS, fmax 0.025 eV/Å, the paper's), the same as
/// `curvhop relax` uses.
pub fn relax_defaults() -> RelaxOptions {
    RelaxOptions::default()
}

fn default_seed() -> u64 {
    1
}

fn default_potential() -> PotentialConfig {
    PotentialConfig::LennardJones(Default::default())
}

/// A whole search configuration file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The starting structure (extended XYZ), relative to the config file.
    pub structure: PathBuf,
    /// The one seed every random draw derives from.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The energy model.
    #[serde(default = "default_potential")]
    pub potential: PotentialConfig,
    /// Basin-hopping settings.
    #[serde(default)]
    pub search: SearchOptions,
    /// Local relaxation settings (defaults: [`relax_defaults`]).
    #[serde(default = "relax_defaults")]
    pub relax: RelaxOptions,
    /// Trial moves (`curvhop_search::moves::MoveOptions`).
    #[serde(default)]
    pub moves: MoveOptions,
    /// What makes two minima one: polish, tolerances (`minima::store::DuplicateOptions`).
    #[serde(default)]
    pub duplicates: DuplicateOptions,
}

/// Levenshtein edit distance between two keys.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut previous = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let substitute = previous + usize::from(ca != cb);
            previous = row[j + 1];
            row[j + 1] = substitute.min(row[j] + 1).min(previous + 1);
        }
    }
    row[b.len()]
}

/// The candidate nearest to `word` by edit distance, if near enough to be a likely misspelling.
pub fn nearest<'a>(word: &str, candidates: &[&'a str]) -> Option<&'a str> {
    candidates
        .iter()
        .map(|c| (edit_distance(&word.to_lowercase(), &c.to_lowercase()), *c))
        .filter(|(d, c)| *d <= (c.len().max(word.len()) / 2).max(1))
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// 1-based line and column of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The `[table]` header in force at byte `offset`, if any.
fn table_at(text: &str, offset: usize) -> Option<String> {
    text[..offset.min(text.len())]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string())
}

/// The line where `key` is set in `table` (`""` for the top level), 0 if absent.
pub fn key_line(text: &str, table: &str, key: &str) -> usize {
    let mut current = String::new();
    for (number, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.starts_with('[') {
            current = line
                .trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_string();
            continue;
        }
        if current == table
            && let Some((name, _)) = line.split_once('=')
            && name.trim().trim_matches('"') == key
        {
            return number + 1;
        }
    }
    0
}

/// Words in backticks, e.g. from serde's "unknown field `x`, expected one of `a`, `b`".
fn backticked(message: &str) -> Vec<&str> {
    message.split('`').skip(1).step_by(2).collect()
}

/// Turn a toml/serde error into a message that names the key, its table and the nearest valid key.
fn explain(text: &str, file: &str, error: &toml::de::Error) -> ConfigError {
    let message = error.message().trim().to_string();
    let mut offset = error.span().map(|s| s.start);
    let words = backticked(&message);
    let unknown_field = message.starts_with("unknown field");
    let unknown_variant = message.starts_with("unknown variant");
    let mut text_message = message.clone();
    // Internally tagged tables (e.g. [potential]) report the whole table's
    // span: find the word the message names (a key, a value such as an atom
    // selection) from there on.
    if let Some(word) = words.first().filter(|w| !w.is_empty()) {
        let from = offset.unwrap_or(0).min(text.len());
        if !text[from..].starts_with(word)
            && let Some(at) = text[from..].find(word)
        {
            offset = Some(from + at);
        }
    }
    if (unknown_field || unknown_variant) && !words.is_empty() {
        let word = words[0];
        let candidates: Vec<&str> = words[1..].to_vec();
        let table = offset.and_then(|o| table_at(text, o));
        text_message = if table.as_deref() == Some(word) {
            format!("unknown table `{word}`")
        } else {
            let place =
                table.map_or_else(|| "at the top level".to_string(), |t| format!("in [{t}]"));
            // A value is named with its key: the text before `=` on its line.
            let key = offset
                .filter(|_| unknown_variant)
                .and_then(|o| text[..o.min(text.len())].rsplit('\n').next())
                .and_then(|line| line.split_once('='))
                .map(|(key, _)| key.trim().trim_matches('"'))
                .filter(|key| !key.is_empty())
                .map_or_else(String::new, |key| format!(" for `{key}`"));
            let what = if unknown_field { "key" } else { "value" };
            format!("unknown {what} `{word}`{key} {place}")
        };
        if let Some(suggestion) = nearest(word, &candidates) {
            text_message.push_str(&format!("; did you mean `{suggestion}`?"));
        }
        if !candidates.is_empty() {
            text_message.push_str(&format!(" (expected one of {})", candidates.join(", ")));
        }
    }
    let (line, column) = offset.map_or((1, 1), |o| line_column(text, o));
    ConfigError::Syntax {
        file: file.to_string(),
        line,
        column,
        message: text_message,
    }
}

/// Parse TOML `text` into `T`; `file` names it in errors. Every TOML input
/// of the program is read through here, so every error names file, line and
/// column, and a misspelt key or value the nearest valid one.
pub fn from_toml<T: serde::de::DeserializeOwned>(text: &str, file: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| explain(text, file, &e))
}

/// Read the TOML file at `path` into `T`, with [`from_toml`]'s errors; also
/// returns the text, for errors found later that name a key's line ([`key_line`]).
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<(T, String), ConfigError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
        file: file.clone(),
        message: e.to_string(),
    })?;
    Ok((from_toml(&text, &file)?, text))
}

/// The tables of a config file that `curvhop energy` and `curvhop relax
/// --config FILE` take (other tables are other subcommands' business).
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct ModelTables {
    /// The `[potential]` table.
    pub potential: Option<PotentialConfig>,
    /// The `[relax]` table.
    pub relax: Option<RelaxOptions>,
}

impl ModelTables {
    /// Read the `[potential]` and `[relax]` tables of the file at `path`.
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        Ok(read_toml(path)?.0)
    }
}

impl Config {
    /// Parse a config from `text`; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        let config: Config = from_toml(text, file)?;
        config.validate(text, file)?;
        Ok(config)
    }

    /// Read and parse the config file at `path`.
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        let (config, text): (Config, String) = read_toml(path)?;
        config.validate(&text, &path.display().to_string())?;
        Ok(config)
    }

    /// The structure file's path, relative paths taken from the config file's directory.
    pub fn structure_path(&self, config_path: &Path) -> PathBuf {
        if self.structure.is_absolute() {
            self.structure.clone()
        } else {
            config_path
                .parent()
                .unwrap_or(Path::new("."))
                .join(&self.structure)
        }
    }

    /// Check every number's range, naming the key and its line.
    pub fn validate(&self, text: &str, file: &str) -> Result<(), ConfigError> {
        let invalid =
            |table: &str, key: &str, value: String, expected: &str| ConfigError::Invalid {
                file: file.to_string(),
                line: key_line(text, table, key),
                key: format!("{table}.{key}"),
                value,
                expected: expected.to_string(),
            };
        let s = &self.search;
        if s.walkers == 0 || s.walkers > 1024 {
            return Err(invalid(
                "search",
                "walkers",
                s.walkers.to_string(),
                "an integer from 1 to 1024",
            ));
        }
        if s.checkpoint_steps == 0 {
            return Err(invalid(
                "search",
                "checkpoint_steps",
                s.checkpoint_steps.to_string(),
                "an integer ≥ 1",
            ));
        }
        let positive = [
            ("temperature", s.temperature),
            ("checkpoint_seconds", s.checkpoint_seconds),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(invalid(
                    "search",
                    key,
                    value.to_string(),
                    "a finite number > 0",
                ));
            }
        }
        if let Some(kt) = s.kt
            && !(kt.is_finite() && kt > 0.0)
        {
            return Err(invalid(
                "search",
                "kT",
                kt.to_string(),
                "a finite number > 0",
            ));
        }
        if !(s.bond_tolerance.is_finite() && s.bond_tolerance >= 0.0) {
            return Err(invalid(
                "search",
                "bond_tolerance",
                s.bond_tolerance.to_string(),
                "a finite number ≥ 0 (Å)",
            ));
        }
        if let Err(minima::store::StoreError::Tolerance { key, value }) = self.duplicates.validate()
        {
            return Err(invalid(
                "duplicates",
                key,
                value.to_string(),
                "a finite number > 0",
            ));
        }
        if let Err(relax::RelaxError::InvalidOption {
            key,
            value,
            expected,
        }) = self.relax.validate()
        {
            let table = if key.starts_with("fire.") {
                "relax.fire"
            } else {
                "relax"
            };
            let short = key.trim_start_matches("fire.");
            return Err(invalid(table, short, value, expected));
        }
        if let Err(error) = self.moves.validate() {
            let line = text
                .lines()
                .position(|l| l.trim() == "[moves]")
                .map_or(0, |i| i + 1);
            return Err(ConfigError::Moves {
                file: file.to_string(),
                line,
                message: error.to_string(),
            });
        }
        Ok(())
    }
}

/// The one way from a config to a search, for the program and xtask alike.
impl Config {
    /// The config a search was started with, from its checkpoint's context
    /// (the resolved config as JSON, see `curvhop search`); `None` when the
    /// context is not one (a search started by a program without a config).
    pub fn from_context(context: &serde_json::Value) -> Option<Self> {
        serde_json::from_value(context.clone()).ok()
    }

    /// The basin-hopping settings of `[search]` and `seed`, with the defaults
    /// that depend on `[moves]` resolved: the dissociation check is on for
    /// curvilinear moves, and a checked search stays on intact molecules.
    pub fn basin_settings(&self) -> BasinSettings {
        let s = &self.search;
        let dissociation_check = s
            .dissociation_check
            .unwrap_or(self.moves.coords != MoveCoordinates::Cartesian);
        BasinSettings {
            steps: s.steps,
            kt: s.kt(),
            acceptance: s.acceptance,
            walkers: s.walkers,
            dissociation_check,
            accept_dissociated: s.accept_dissociated.unwrap_or(!dissociation_check),
            new_contacts: s.new_contacts,
            dissociation: s.dissociation,
            seed: self.seed,
        }
    }

    /// The molecules of `reference`: `[search] molecules`, else the bonded
    /// fragments of molecular elements.
    pub fn molecules(&self, reference: &Structure) -> Result<Molecules, ClassifyError> {
        let s = &self.search;
        match &s.molecules {
            Some(selections) => Molecules::from_selections(reference, selections, s.bond_tolerance),
            None => Molecules::detect(reference, s.bond_tolerance),
        }
    }

    /// One trial move of `[moves]` per walker, checked against `reference`.
    pub fn movers(&self, reference: &Structure) -> Result<Vec<Box<dyn TrialMove>>, MoveError> {
        (0..self.search.walkers)
            .map(|_| build_move(&self.moves, reference))
            .collect()
    }

    /// A new search from `structure` with `potential` and `molecules` (see
    /// [`Config::molecules`]); `context` is stored in its checkpoints.
    pub fn search<'p>(
        &self,
        potential: &'p dyn Potential,
        structure: Structure,
        molecules: Molecules,
        context: serde_json::Value,
    ) -> Result<Search<'p>, SearchError> {
        let mut search = Search::new(
            potential,
            structure,
            self.relax.clone(),
            molecules,
            self.duplicates.clone(),
            self.basin_settings(),
            context,
        )?;
        search.set_max_worker_deaths(self.search.max_worker_deaths);
        search.set_max_engine_failures(self.search.max_engine_failures);
        Ok(search)
    }

    /// The search of `checkpoint` continued with this config's settings.
    pub fn resume<'p>(
        &self,
        potential: &'p dyn Potential,
        checkpoint: Checkpoint,
        molecules: Molecules,
    ) -> Result<Search<'p>, SearchError> {
        let mut search = Search::resume(
            potential,
            checkpoint,
            self.relax.clone(),
            molecules,
            self.basin_settings(),
        )?;
        search.set_max_worker_deaths(self.search.max_worker_deaths);
        search.set_max_engine_failures(self.search.max_engine_failures);
        Ok(search)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error(text: &str) -> String {
        match Config::parse(text, "run.toml") {
            Ok(config) => panic!("accepted {config:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_minimal_config_has_serving_defaults() -> Result<(), ConfigError> {
        let config = Config::parse("structure = \"lj13.xyz\"\n", "run.toml")?;
        assert_eq!(config.seed, 1);
        assert_eq!(config.search.steps, 100);
        assert_eq!(config.search.walkers, 1);
        assert_eq!(config.search.acceptance, Acceptance::Lowest);
        assert!((config.search.kt() - 300.0 * BOLTZMANN_EV_PER_K).abs() < 1e-15);
        assert_eq!(config.relax.fmax, 0.025);
        assert_eq!(config.moves.coords, crate::moves::MoveCoordinates::Dic);
        assert_eq!(config.duplicates, DuplicateOptions::default());
        assert_eq!(config.duplicates.polish_fmax, 3e-4);
        assert_eq!(
            config.structure_path(Path::new("dir/run.toml")),
            PathBuf::from("dir/lj13.xyz")
        );
        let full = Config::parse(
            "structure = \"a.xyz\"\nseed = 7\n[potential]\nkind = \"lj\"\n[search]\nsteps = 5\nkT = 0.8\nacceptance = \"current\"\nmolecules = [\"tag:0\"]\n[relax]\nfmax = 0.01\n[moves]\nstep_width = 0.3\n",
            "run.toml",
        )?;
        assert_eq!(full.search.kt(), 0.8);
        assert_eq!(full.search.acceptance, Acceptance::Current);
        assert_eq!(
            full.search.molecules,
            Some(vec![Selection::Tags(vec![(0, 0)])])
        );
        Ok(())
    }

    /// Every key that takes atoms reads one grammar: the same texts are
    /// accepted (and rejected) by `[search] molecules`, `[moves] subsystems`,
    /// `[moves] constrain = ["atoms:SEL"]` and a composite part's `atoms`.
    #[test]
    fn every_key_that_takes_atoms_accepts_the_same_selections() -> Result<(), ConfigError> {
        // The four keys, on lines 5, 8, 11 and 12, each given its own text.
        let config_of = |texts: [&str; 4]| {
            let [part, molecules, subsystems, constrain] = texts;
            format!(
                "structure = \"a.xyz\"\n[potential]\nkind = \"composite\"\n\
                 [[potential.parts]]\natoms = \"{part}\"\nkind = \"lj\"\n\
                 [search]\nmolecules = [\"{molecules}\"]\n\
                 [moves]\ncoords = \"cdic\"\nsubsystems = [\"{subsystems}\"]\nconstrain = [\"atoms:{constrain}\"]\n"
            )
        };
        let config_with = |text: &str| config_of([text; 4]);
        for text in [
            "all",
            "fixed",
            "free",
            "tag:0",
            "tag:0-1",
            "tag:-1,2",
            "index:0-3,7",
            "element:C,H",
        ] {
            let expected: Selection =
                text.parse()
                    .map_err(|e: atoms::SelectionError| ConfigError::Read {
                        file: text.into(),
                        message: e.to_string(),
                    })?;
            let config = Config::parse(&config_with(text), "run.toml")?;
            assert_eq!(
                config.search.molecules,
                Some(vec![expected.clone()]),
                "{text}"
            );
            assert_eq!(config.moves.subsystems, vec![expected.clone()], "{text}");
            assert_eq!(
                config.moves.constrain,
                vec![constraints::Constraint::Atoms(expected.clone())],
                "{text}"
            );
            match &config.potential {
                PotentialConfig::Composite(c) => assert_eq!(c.parts[0].atoms, expected),
                other => panic!("{other:?}"),
            }
        }
        for text in ["tags:0", "tag:q", "index:-1", "element:Xx", "all:1"] {
            for (key, line) in [5, 8, 11, 12].into_iter().enumerate() {
                let mut texts = ["all"; 4];
                texts[key] = text;
                let e = error(&config_of(texts));
                assert!(e.contains(&format!("`{text}`")), "{text}: {e}");
                // The key's own line (for the composite part, not the
                // [potential] header that serde reports).
                assert!(e.starts_with(&format!("run.toml:{line}:")), "{text}: {e}");
            }
        }
        Ok(())
    }

    #[test]
    fn misspelt_keys_name_the_key_the_line_and_the_nearest_valid_key() {
        let e = error("structure = \"a.xyz\"\n[search]\nsteps = 3\nstpes = 5\n");
        assert!(e.starts_with("run.toml:4:"), "{e}");
        assert!(e.contains("unknown key `stpes` in [search]"), "{e}");
        assert!(e.contains("did you mean `steps`?"), "{e}");

        let e = error("structure = \"a.xyz\"\nsed = 5\n");
        assert!(
            e.contains("`sed` at the top level; did you mean `seed`?"),
            "{e}"
        );

        let e = error("structure = \"a.xyz\"\n[relax]\nfmx = 0.01\n");
        assert!(
            e.contains("run.toml:3:") && e.contains("did you mean `fmax`?"),
            "{e}"
        );

        let e = error("structure = \"a.xyz\"\n[search]\nacceptance = \"lowst\"\n");
        assert!(e.contains("did you mean `lowest`?"), "{e}");

        let e = error("structure = \"a.xyz\"\n[potential]\nkind = \"lj\"\nepsilom = 2.0\n");
        assert!(
            e.contains("`epsilom`") && e.contains("did you mean `epsilon`?"),
            "{e}"
        );
        assert!(e.starts_with("run.toml:4:"), "{e}");

        let e = error("[search]\nsteps = 3\n");
        assert!(e.contains("structure"), "{e}");
        let e = error("structure = \"a.xyz\"\n[search]\nsteps = \"many\"\n");
        assert!(e.starts_with("run.toml:3:"), "{e}");
    }

    #[test]
    fn out_of_range_values_name_the_key_and_line() {
        let e = error("structure = \"a.xyz\"\n[search]\n\nwalkers = 0\n");
        assert_eq!(
            e,
            "run.toml:4: `search.walkers` = 0: expected an integer from 1 to 1024"
        );
        let e = error("structure = \"a.xyz\"\n[moves]\nfraction = 1.5\n");
        assert!(
            e.starts_with("run.toml:2: [moves]:") && e.contains("fraction"),
            "{e}"
        );
        let e = error("structure = \"a.xyz\"\n[duplicates]\n\nrmsd_tolerance = 0\n");
        assert_eq!(
            e,
            "run.toml:4: `duplicates.rmsd_tolerance` = 0: expected a finite number > 0"
        );
        let e = error("structure = \"a.xyz\"\n[duplicates]\npolish = 0.01\n");
        assert!(e.contains("did you mean `polish_fmax`?"), "{e}");
        let e = error("structure = \"a.xyz\"\n[relax]\nfmax = -1\n");
        assert!(e.starts_with("run.toml:3: `relax.fmax`"), "{e}");
    }

    #[test]
    fn the_relax_fallback_is_parsed_and_a_wrong_one_names_the_key() -> Result<(), ConfigError> {
        let config = Config::parse(
            "structure = \"a.xyz\"\n[relax]\nfallback = \"bfgs\"\n",
            "run.toml",
        )?;
        assert_eq!(config.relax.fallback, relax::Fallback::Bfgs);
        let e = error("structure = \"a.xyz\"\n[relax]\nfallback = \"nonsense\"\n");
        assert!(
            e.starts_with("run.toml:3:") && e.contains("fallback"),
            "{e}"
        );
        assert!(e.contains("nonsense") && e.contains("fire"), "{e}");
        Ok(())
    }

    #[test]
    fn edit_distance_suggests_only_near_words() {
        assert_eq!(edit_distance("stpes", "steps"), 2);
        assert_eq!(nearest("stpes", &["steps", "seed"]), Some("steps"));
        assert_eq!(nearest("zzzzzz", &["steps", "seed"]), None);
    }
}
