//! `kind = "valence"` and `kind = "composite"` tables and specs.

mod common;

use atoms::Structure;
use curvhop_potentials::config::{CompositeConfig, CouplingConfig};
use curvhop_potentials::{PotentialConfig, ValenceOptions};
use serde::{Deserialize, Serialize};

use common::data_path;

#[derive(Debug, Deserialize)]
struct File {
    potential: PotentialConfig,
}

fn parse(text: &str) -> Result<PotentialConfig, String> {
    toml::from_str::<File>(text)
        .map(|f| f.potential)
        .map_err(|e| e.to_string())
}

fn parse_error(text: &str) -> String {
    match parse(text) {
        Err(error) => error,
        Ok(config) => panic!("{text:?} parsed as {config:?}"),
    }
}

fn read(name: &str) -> Structure {
    match atoms::io::read_first(&data_path(name)) {
        Ok(s) => s,
        Err(error) => panic!("{name}: {error}"),
    }
}

/// DESIGN.md's composite example.
const DESIGN_EXAMPLE: &str = r#"
[potential]
kind = "composite"
[[potential.parts]]      # each part: an atom selection and a model
atoms = "tag:0"
kind = "valence"         # or "xtb" with method = "gfnff"
[[potential.parts]]
atoms = "element:Ag"
kind = "emt"
[potential.coupling]     # between parts: LJ, UFF (molecule) + INTERFACE (metal)
kind = "lj"
"#;

#[test]
fn valence_tables_parse_with_defaults_and_options() -> Result<(), String> {
    assert_eq!(
        parse("[potential]\nkind = \"valence\"\n")?,
        PotentialConfig::Valence(ValenceOptions::default())
    );
    assert_eq!(
        parse("[potential]\nkind = \"valence\"\nbreak_end = 2.0\ncutoff = 9\nswitch_start = 8\n")?,
        PotentialConfig::Valence(ValenceOptions {
            break_end: 2.0,
            cutoff: 9.0,
            switch_start: 8.0,
            ..ValenceOptions::default()
        })
    );
    let error = parse_error("[potential]\nkind = \"valence\"\nbreak_ends = 2.0\n");
    assert!(
        error.contains("break_ends") && error.contains("break_end"),
        "{error}"
    );
    Ok(())
}

#[test]
fn the_design_example_parses_and_builds_for_ch4_on_ag() -> Result<(), String> {
    let config = parse(DESIGN_EXAMPLE)?;
    let PotentialConfig::Composite(composite) = &config else {
        return Err(format!("not a composite: {config:?}"));
    };
    assert_eq!(composite.parts.len(), 2);
    assert_eq!(composite.parts[0].atoms.to_string(), "tag:0");
    assert_eq!(composite.parts[0].model.kind(), "valence");
    assert!(matches!(
        composite.coupling,
        CouplingConfig::LennardJones(_)
    ));
    let s = read("ch4_ag111_2x2x4.extxyz");
    let model = config.build(&s).map_err(|e| e.to_string())?;
    let energy = model.energy(&s).map_err(|e| e.to_string())?;
    assert!(energy.is_finite());
    // Without a coupling table the default is Lennard-Jones; `none` turns it off.
    let without = DESIGN_EXAMPLE.replace("[potential.coupling]", "[potential.not_coupling]");
    let without = without.replace("kind = \"lj\"", "");
    let without = without.replace(
        "[potential.not_coupling]     # between parts: LJ, UFF (molecule) + INTERFACE (metal)",
        "",
    );
    let PotentialConfig::Composite(c) = parse(&without)? else {
        return Err("not composite".into());
    };
    assert_eq!(c.coupling, CouplingConfig::default());
    // A part may ignore the cell.
    let isolated =
        DESIGN_EXAMPLE.replace("atoms = \"tag:0\"", "atoms = \"tag:0\"\nperiodic = false");
    let PotentialConfig::Composite(c) = parse(&isolated)? else {
        return Err("not composite".into());
    };
    assert!(!c.parts[0].periodic && c.parts[1].periodic);
    let isolated_energy = parse(&isolated)?
        .build(&s)
        .map_err(|e| e.to_string())?
        .energy(&s)
        .map_err(|e| e.to_string())?;
    assert_ne!(isolated_energy, energy);
    let none = DESIGN_EXAMPLE.replace("kind = \"lj\"", "kind = \"none\"");
    let uncoupled = parse(&none)?.build(&s).map_err(|e| e.to_string())?;
    assert_ne!(uncoupled.energy(&s).map_err(|e| e.to_string())?, energy);
    Ok(())
}

#[test]
fn composite_mistakes_are_named() {
    // A misspelt option of a part's model.
    let text = DESIGN_EXAMPLE.replace("kind = \"valence\"", "kind = \"valence\"\nbreak_ned = 2.0");
    let error = parse_error(&text);
    assert!(error.contains("break_ned"), "{error}");
    // An unknown model kind in a part.
    let error = parse_error(&DESIGN_EXAMPLE.replace("kind = \"emt\"", "kind = \"emtt\""));
    assert!(error.contains("emtt"), "{error}");
    // An unknown coupling kind.
    let error = parse_error(&DESIGN_EXAMPLE.replace("kind = \"lj\"", "kind = \"coulomb\""));
    assert!(error.contains("coulomb"), "{error}");
    // A part without atoms.
    let error = parse_error(&DESIGN_EXAMPLE.replace("atoms = \"tag:0\"", ""));
    assert!(error.contains("atoms"), "{error}");

    let s = read("ch4_ag111_2x2x4.extxyz");
    let build_error = |text: &str| match parse(text) {
        Ok(config) => match config.build(&s) {
            Err(error) => error.to_string(),
            Ok(_) => panic!("{text} built"),
        },
        Err(error) => panic!("{error}"),
    };
    // A selection that does not parse is an error of the file itself, naming
    // the selection and what is expected (a config file's reader maps it to
    // the line of the `atoms` key: see curvhop_search::config).
    let error = parse_error(&DESIGN_EXAMPLE.replace("tag:0", "tags:0"));
    assert!(
        error.contains("invalid atom selection `tags:0`") && error.contains("expected all"),
        "{error}"
    );
    // Atoms left out of every part.
    let error = build_error(&DESIGN_EXAMPLE.replace("element:Ag", "index:0-3"));
    assert!(error.contains("in no part"), "{error}");
    // A model that cannot treat its part: EMT has no sulphur, valence no silver.
    let error = build_error(&DESIGN_EXAMPLE.replace("tag:0", "element:Ag").replace(
        "atoms = \"element:Ag\"\nkind = \"emt\"",
        "atoms = \"tag:0\"\nkind = \"emt\"",
    ));
    assert!(
        error.contains("parts[0]") && error.contains("Ag"),
        "{error}"
    );
}

#[test]
fn specs_accept_valence_and_send_composite_to_a_config_file() {
    assert!(matches!(
        PotentialConfig::from_spec("valence"),
        Ok(PotentialConfig::Valence(_))
    ));
    let error = match PotentialConfig::from_spec("composite") {
        Err(error) => error.to_string(),
        Ok(config) => panic!("{config:?}"),
    };
    assert!(error.contains("--config"), "{error}");
    assert!(PotentialConfig::KINDS.contains(&"valence"));
    assert!(PotentialConfig::KINDS.contains(&"composite"));
}

#[test]
fn composite_configs_round_trip_through_toml() -> Result<(), String> {
    #[derive(Serialize)]
    struct Out<'a> {
        potential: &'a PotentialConfig,
    }
    let config = parse(DESIGN_EXAMPLE)?;
    let text = toml::to_string(&Out { potential: &config }).map_err(|e| e.to_string())?;
    assert_eq!(parse(&text)?, config, "{text}");
    let bare = CompositeConfig {
        parts: Vec::new(),
        coupling: CouplingConfig::None,
    };
    let text = toml::to_string(&Out {
        potential: &PotentialConfig::Composite(bare.clone()),
    })
    .map_err(|e| e.to_string())?;
    assert_eq!(parse(&text)?, PotentialConfig::Composite(bare), "{text}");
    Ok(())
}
