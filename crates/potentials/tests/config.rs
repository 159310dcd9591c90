//! `[potential]` tables, `--potential` specs and overrides.

use atoms::{Cell, Structure};
use curvhop_potentials::config::{LennardJonesConfig, MorseConfig};
use curvhop_potentials::{ParameterOverrides, PotentialConfig, PotentialError};
use serde::Deserialize;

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

#[test]
fn tables_parse_with_defaults() -> Result<(), String> {
    assert_eq!(
        parse("[potential]\nkind = \"lj\"\nepsilon = 0.5\ncutoff = 3.0\n")?,
        PotentialConfig::LennardJones(LennardJonesConfig {
            epsilon: 0.5,
            sigma: 1.0,
            cutoff: Some(3.0)
        })
    );
    assert_eq!(
        parse("[potential]\nkind = \"morse\"\nrho = 3.0\n")?,
        PotentialConfig::Morse(MorseConfig {
            rho: 3.0,
            ..MorseConfig::default()
        })
    );
    assert_eq!(parse("[potential]\nkind = \"emt\"\n")?.kind(), "emt");
    Ok(())
}

#[test]
fn misspelt_keys_and_kinds_are_named() {
    let error = parse_error("[potential]\nkind = \"lj\"\nsigmaa = 2.0\n");
    assert!(error.contains("sigmaa"), "{error}");
    assert!(
        error.contains("sigma") && error.contains("cutoff"),
        "{error}"
    );
    let error = parse_error("[potential]\nkind = \"emt\"\ncutoff = 2.0\n");
    assert!(error.contains("cutoff"), "{error}");
    let error = parse_error("[potential]\nkind = \"ljj\"\n");
    assert!(
        error.contains("ljj") && error.contains("morse") && error.contains("emt"),
        "{error}"
    );
    let error = parse_error("[potential]\nepsilon = 1.0\n");
    assert!(error.contains("kind"), "{error}");
    let error = parse_error("[potential]\nkind = \"lj\"\nsigma = \"big\"\n");
    assert!(
        error.contains("sigma") || error.contains("invalid type"),
        "{error}"
    );
}

#[test]
fn specs_name_the_allowed_models() -> Result<(), PotentialError> {
    assert_eq!(PotentialConfig::from_spec("lj")?.kind(), "lj");
    assert_eq!(PotentialConfig::from_spec("Morse")?.kind(), "morse");
    assert_eq!(PotentialConfig::from_spec(" emt ")?.kind(), "emt");
    match PotentialConfig::from_spec("foo") {
        Err(error @ PotentialError::UnknownModel { .. }) => {
            assert_eq!(
                error.to_string(),
                "unknown potential `foo`; allowed: lj, morse, emt, valence, composite, xtb, ipi"
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        PotentialConfig::from_spec("lj:gfn2"),
        Err(PotentialError::InvalidParameter { .. })
    ));
    Ok(())
}

#[test]
fn overrides_replace_parameters_and_reject_foreign_ones() -> Result<(), PotentialError> {
    let mut lj = PotentialConfig::from_spec("lj")?;
    lj.apply(&ParameterOverrides {
        sigma: Some(3.4),
        cutoff: Some(8.5),
        ..Default::default()
    })?;
    assert_eq!(
        lj,
        PotentialConfig::LennardJones(LennardJonesConfig {
            epsilon: 1.0,
            sigma: 3.4,
            cutoff: Some(8.5)
        })
    );
    let mut morse = PotentialConfig::from_spec("morse")?;
    match morse.apply(&ParameterOverrides {
        sigma: Some(1.0),
        ..Default::default()
    }) {
        Err(PotentialError::InvalidParameter {
            model,
            name,
            reason,
        }) => {
            assert_eq!((model.as_str(), name.as_str()), ("morse", "sigma"));
            assert!(reason.contains("r0") && reason.contains("rho"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    let mut emt = PotentialConfig::from_spec("emt")?;
    assert!(
        emt.apply(&ParameterOverrides {
            epsilon: Some(1.0),
            ..Default::default()
        })
        .is_err()
    );
    Ok(())
}

#[test]
fn build_checks_the_structure() -> Result<(), PotentialError> {
    let dimer = Structure::new(vec![29, 29], vec![[0.0; 3], [2.5, 0.0, 0.0]]);
    let lj = PotentialConfig::from_spec("lj")?.build(&dimer)?;
    let direct = curvhop_potentials::LennardJones::default();
    assert_eq!(
        lj.energy(&dimer)?,
        curvhop_potentials::Potential::energy(&direct, &dimer)?
    );
    let periodic = dimer
        .clone()
        .with_cell(Cell::orthorhombic(5.0, 5.0, 5.0), [true; 3]);
    assert!(matches!(
        PotentialConfig::from_spec("lj")?.build(&periodic),
        Err(PotentialError::Unsupported { .. })
    ));
    let iron = Structure::new(vec![26], vec![[0.0; 3]]);
    assert!(matches!(
        PotentialConfig::from_spec("emt")?.build(&iron),
        Err(PotentialError::UnknownElement { .. })
    ));
    let bad = PotentialConfig::LennardJones(LennardJonesConfig {
        sigma: 0.0,
        ..Default::default()
    });
    assert!(matches!(
        bad.build(&dimer),
        Err(PotentialError::InvalidParameter { .. })
    ));
    Ok(())
}

#[test]
fn configs_round_trip_through_toml() -> Result<(), String> {
    for config in [
        PotentialConfig::from_spec("lj").map_err(|e| e.to_string())?,
        PotentialConfig::Morse(MorseConfig {
            cutoff: Some(2.0),
            ..Default::default()
        }),
        PotentialConfig::from_spec("emt").map_err(|e| e.to_string())?,
    ] {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            potential: &'a PotentialConfig,
        }
        let text = toml::to_string(&Out { potential: &config }).map_err(|e| e.to_string())?;
        assert_eq!(parse(&text)?, config, "{text}");
    }
    Ok(())
}
