//! Structures shared by the search's integration tests.

use atoms::Structure;
use curvhop_search::{BasinSettings, Checkpoint, Search};
use minima::classify::Molecules;
use minima::store::DuplicateOptions;
use potentials::Potential;

/// LJ7 near its minimum.
pub fn cluster() -> Structure {
    Structure::new(
        vec![18; 7],
        vec![
            [0.0, 0.0, 0.0],
            [1.1, 0.0, 0.0],
            [0.55, 0.95, 0.0],
            [0.55, 0.32, 0.9],
            [-0.55, 0.95, 0.0],
            [1.65, 0.95, 0.0],
            [0.55, 0.32, -0.9],
        ],
    )
}

/// A search of [`cluster`] with `potential` (relaxation defaults, no
/// molecules): new, or continued from `checkpoint`.
pub fn cluster_search<'p>(
    potential: &'p dyn Potential,
    checkpoint: Option<Checkpoint>,
    settings: BasinSettings,
) -> Search<'p> {
    let start = cluster();
    let molecules = Molecules::detect(&start, 0.5).expect("molecules");
    let relax = curvhop_search::config::relax_defaults();
    match checkpoint {
        None => Search::new(
            potential,
            start,
            relax,
            molecules,
            DuplicateOptions::default(),
            settings,
            serde_json::Value::Null,
        ),
        Some(checkpoint) => Search::resume(potential, checkpoint, relax, molecules, settings),
    }
    .expect("search")
}
