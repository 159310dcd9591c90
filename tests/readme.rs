//! The README examples of the curvhop crates, as doctests: `cargo test -p
//! end-to-end --doc` runs each exactly as a user of the published crates
//! would write it.

#[cfg(doctest)]
mod readmes {
    #[doc = include_str!("../crates/atoms/README.md")]
    struct Atoms;
    #[doc = include_str!("../crates/internals/README.md")]
    struct Internals;
    #[doc = include_str!("../crates/dic/README.md")]
    struct Dic;
    #[doc = include_str!("../crates/constraints/README.md")]
    struct Constraints;
    #[doc = include_str!("../crates/potentials/README.md")]
    struct Potentials;
    #[doc = include_str!("../crates/relax/README.md")]
    struct Relax;
    #[doc = include_str!("../crates/minima/README.md")]
    struct Minima;
    #[doc = include_str!("../crates/search/README.md")]
    struct Search;
    #[doc = include_str!("../crates/cli/README.md")]
    struct Cli;
}
