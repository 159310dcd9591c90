//! A search directory read back for reports (`curvhop analyze`): the
//! checkpoint, the steps it covers, the config the search ran with and the
//! adsorption sites its intact minima visited, as typed values. Drawing is
//! the program's business; what is counted is decided here.

use std::collections::BTreeMap;
use std::path::Path;

use minima::classify::{ClassifyError, Molecules};
use minima::sites::{SiteKind, SitesError, SurfaceSites};

use crate::basin::{Checkpoint, StepRecord};
use crate::config::Config;
use crate::output::{OutputError, SUMMARY_FILE, read_checkpoint, read_steps};

/// Bond tolerance (Å) for a checkpoint whose config cannot be recovered: the
/// `[search] bond_tolerance` default.
const DEFAULT_BOND_TOLERANCE: f64 = 0.5;

/// Why a search directory cannot be reported on.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The checkpoint or the steps log cannot be read (the error names the file).
    #[error("{0}")]
    Output(OutputError),
    /// `summary.json` cannot be read or is not JSON.
    #[error("{path}: {message}")]
    Summary {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
}

// Wrapped errors are part of the message, not a `source()`, so a chain
// printed with `{:#}` says each thing once (one policy in every crate).
impl From<OutputError> for ReportError {
    fn from(error: OutputError) -> Self {
        ReportError::Output(error)
    }
}

/// A search directory as written by a search (or the part a checkpoint covers).
#[derive(Clone, Debug)]
pub struct SearchDirectory {
    /// `checkpoint.json`.
    pub checkpoint: Checkpoint,
    /// The lines of `steps.jsonl` the checkpoint covers (the start's first).
    pub records: Vec<StepRecord>,
    /// The config the search was started with, recovered from the
    /// checkpoint's context; `None` for a search started without one.
    pub config: Option<Config>,
    /// `summary.json`, keys as written.
    pub summary: serde_json::Map<String, serde_json::Value>,
}

/// Where the intact minima of a search sit on a slab's surface.
#[derive(Clone, Debug)]
pub struct SiteVisits {
    /// The slab's high-symmetry sites and primitive surface cell.
    pub sites: SurfaceSites,
    /// The anchor's lateral position of every intact relaxation, folded into
    /// the primitive cell (Å, relative to the sites' origin).
    pub points: Vec<[f64; 2]>,
    /// Relaxations counted at their nearest site.
    pub counts: BTreeMap<SiteKind, usize>,
}

impl SearchDirectory {
    /// Read the search directory `dir`.
    pub fn read(dir: &Path) -> Result<Self, ReportError> {
        let checkpoint = read_checkpoint(dir)?;
        let records = read_steps(dir, &checkpoint)?;
        let config = Config::from_context(&checkpoint.context);
        let path = dir.join(SUMMARY_FILE);
        let summary = std::fs::read_to_string(&path)
            .map_err(|e| format!("reading: {e}"))
            .and_then(|text| serde_json::from_str(&text).map_err(|e| format!("not JSON: {e}")))
            .map_err(|message| ReportError::Summary {
                path: path.clone(),
                message,
            })?;
        Ok(Self {
            checkpoint,
            records,
            config,
            summary,
        })
    }

    /// The molecules of the search, as it set them up: its config's
    /// `[search] molecules`, else the bonded fragments of the reference.
    pub fn molecules(&self) -> Result<Molecules, ClassifyError> {
        let reference = &self.checkpoint.reference;
        match &self.config {
            Some(config) => config.molecules(reference),
            None => Molecules::detect(reference, DEFAULT_BOND_TOLERANCE),
        }
    }

    /// The sites visited by the centre of mass of `anchor` (atom indices) in
    /// every intact relaxation, for a slab (periodic along x and y only) and a
    /// non-empty anchor; `None` otherwise. `molecule_atoms` are left out of the slab.
    pub fn site_visits(
        &self,
        anchor: &[usize],
        molecule_atoms: &[usize],
    ) -> Result<Option<SiteVisits>, SitesError> {
        let reference = &self.checkpoint.reference;
        if reference.pbc != [true, true, false] || anchor.is_empty() {
            return Ok(None);
        }
        let sites = SurfaceSites::detect(reference, molecule_atoms)?;
        let mut points = Vec::new();
        let mut counts = BTreeMap::new();
        for record in &self.records {
            let (Some(id), Some(true)) = (record.minimum, record.intact) else {
                continue;
            };
            let Some(minimum) = self.checkpoint.minima.get(id) else {
                continue;
            };
            let p = anchor_position(&minimum.structure, anchor);
            let folded = sites.fold([p[0], p[1]]);
            *counts.entry(sites.nearest(folded).0).or_default() += 1;
            points.push(folded);
        }
        Ok(Some(SiteVisits {
            sites,
            points,
            counts,
        }))
    }
}

/// Centre of mass of `atoms` in `structure` (Å), unwrapped by minimum image
/// around the first atom so that a molecule across the cell's edge is whole.
fn anchor_position(structure: &atoms::Structure, atoms: &[usize]) -> [f64; 3] {
    let Some(&first) = atoms.first() else {
        return [0.0; 3];
    };
    let origin = structure.positions[first];
    let positions: Vec<[f64; 3]> = atoms
        .iter()
        .map(|&i| {
            let d = structure.displacement(first, i).unwrap_or([0.0; 3]);
            [origin[0] + d[0], origin[1] + d[1], origin[2] + d[2]]
        })
        .collect();
    let masses: Vec<f64> = atoms.iter().map(|&i| structure.element(i).mass).collect();
    dic::frame::centre_of_mass(&positions, &masses)
}
