//! One policy for wrapped errors in every crate: the cause is part of the
//! message and never also a `source()`, so a chain printed with `{:#}` (as
//! the CLI does) says each thing once.

use std::error::Error;

use atoms::CellError;
use atoms::io::ReadError;
use curvhop_search::SearchError;
use curvhop_search::output::OutputError;
use curvhop_search::report::ReportError;
use internals::InternalsError;
use minima::classify::ClassifyError;
use minima::store::StoreError;
use potentials::PotentialError;
use relax::RelaxError;

/// The message of `error` and its whole `source()` chain, joined as anyhow's `{:#}` does.
fn chain(error: &dyn Error) -> String {
    let mut text = error.to_string();
    let mut next = error.source();
    while let Some(cause) = next {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        next = cause.source();
    }
    text
}

fn singular() -> CellError {
    CellError::Singular { volume: 0.0 }
}

#[test]
fn wrapped_errors_say_their_cause_once() {
    let cell = singular().to_string();
    let cases: Vec<(Box<dyn Error>, String)> = vec![
        (
            Box::new(SearchError::from(StoreError::from(singular()))),
            cell.clone(),
        ),
        (
            Box::new(SearchError::from(ClassifyError::from(
                InternalsError::from(singular()),
            ))),
            cell.clone(),
        ),
        (
            Box::new(SearchError::Start(RelaxError::Potential {
                evaluation: 3,
                error: PotentialError::Engine {
                    model: "xtb".into(),
                    message: "SCF did not converge".into(),
                },
            })),
            "SCF did not converge".into(),
        ),
        (
            Box::new(ReadError::Io {
                path: "start.xyz".into(),
                error: std::io::Error::from(std::io::ErrorKind::NotFound),
            }),
            std::io::Error::from(std::io::ErrorKind::NotFound).to_string(),
        ),
        (
            Box::new(OutputError::Io {
                path: "out/steps.jsonl".into(),
                error: std::io::Error::other("disk full"),
            }),
            "disk full".into(),
        ),
        (
            Box::new(ReportError::from(OutputError::Io {
                path: "out/checkpoint.json".into(),
                error: std::io::Error::other("unreadable"),
            })),
            "unreadable".into(),
        ),
        (
            Box::new(SearchError::StartPanicked("engine exploded".into())),
            "engine exploded".into(),
        ),
    ];
    for (error, cause) in cases {
        let printed = chain(error.as_ref());
        assert_eq!(printed.matches(&cause).count(), 1, "{printed}");
        assert!(error.source().is_none(), "{printed}");
    }
}
