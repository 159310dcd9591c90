//! Structures shared by the search's integration tests.

use atoms::Structure;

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
