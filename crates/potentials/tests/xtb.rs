//! `curvhop_potentials::xtb` against the xtb program, finite differences, the
//! calculator's rebuild policy and its errors (GFN0-xTB, which cannot share
//! a process with GFN2-xTB, is tested in `xtb_gfn0.rs`).
//!
//! Tests that need libxtb and the `xtb` program skip with a message where
//! they are missing, unless `CURVHOP_REQUIRE_XTB=1` (set by `.ci/run`), which
//! turns the skip into a failure so that CI proves they ran.

mod xtb_support;

use std::sync::OnceLock;

use atoms::{Cell, Structure};
use curvhop_potentials::xtb::{HARTREE_IN_EV, Method, Xtb, XtbError, XtbOptions};
use curvhop_potentials::{Potential, PotentialConfig, PotentialError};
use proptest::prelude::*;
use xtb_support::{
    SHARED_MOLECULES, check_forces, compare_with_program, library_result, periodic_water,
    read_molecule, water, xtb_available,
};

#[test]
fn gfnff_and_gfn2_equal_the_program_on_the_shared_molecules() {
    if !xtb_available() {
        return;
    }
    for name in SHARED_MOLECULES {
        let structure = read_molecule(name);
        for method in [Method::GfnFf, Method::Gfn2] {
            compare_with_program(name, &structure, method);
        }
    }
}

#[test]
fn gfn1_equals_the_program() {
    if !xtb_available() {
        return;
    }
    for name in ["methane", "benzene", "retinoic_acid"] {
        compare_with_program(name, &read_molecule(name), Method::Gfn1);
    }
}

#[test]
fn periodic_gfn1_equals_the_program() {
    if !xtb_available() {
        return;
    }
    compare_with_program("periodic water", &periodic_water(), Method::Gfn1);
}

#[test]
fn charge_and_unpaired_electrons_reach_the_library() {
    if !xtb_available() {
        return;
    }
    let neutral = library_result(&water(), XtbOptions::new(Method::Gfn2));
    let cation = library_result(
        &water(),
        XtbOptions {
            charge: 1,
            unpaired_electrons: 1,
            ..XtbOptions::new(Method::Gfn2)
        },
    );
    // Removing an electron from water costs about its ionization energy
    // (12.6 eV measured; GFN2 is shifted by design but stays far above 5 eV).
    let ionization = (cation.energy - neutral.energy) * HARTREE_IN_EV;
    assert!(ionization > 5.0, "ionization energy {ionization} eV");
}

fn gfnff_model() -> &'static Xtb {
    static MODEL: OnceLock<Xtb> = OnceLock::new();
    MODEL.get_or_init(|| Xtb::with_method(Method::GfnFf).expect("libxtb loads"))
}

proptest! {
    // No failure persistence: the tests run in a scratch directory (see
    // `xtb_available`), where proptest cannot find this source file.
    #![proptest_config(ProptestConfig { cases: 12, failure_persistence: None, ..ProptestConfig::default() })]

    /// GFN-FF forces are minus the gradient of its energy, at rattled ethane geometries.
    #[test]
    fn gfnff_forces_are_minus_the_energy_gradient(
        rattle in prop::collection::vec(prop::array::uniform3(-0.08f64..0.08), 8),
    ) {
        if !xtb_available() {
            return Ok(());
        }
        let mut ethane = read_molecule("ethane");
        for (p, d) in ethane.positions.iter_mut().zip(&rattle) {
            for k in 0..3 {
                p[k] += d[k];
            }
        }
        check_forces(gfnff_model(), &ethane, 1e-4, 2e-4);
    }
}

#[test]
fn gfn2_and_periodic_gfn1_forces_are_minus_the_energy_gradient() {
    if !xtb_available() {
        return;
    }
    let tight = |method| XtbOptions {
        accuracy: Some(0.01),
        ..XtbOptions::new(method)
    };
    let gfn2 = Xtb::new(tight(Method::Gfn2)).expect("libxtb loads");
    check_forces(&gfn2, &water(), 1e-4, 1e-3);
    let cell = Cell::new([[6.0, 0.0, 0.0], [0.8, 6.2, 0.0], [0.0, 0.5, 6.4]]);
    let periodic = water().with_cell(cell, [true; 3]);
    let gfn1 = Xtb::new(tight(Method::Gfn1)).expect("libxtb loads");
    check_forces(&gfn1, &periodic, 1e-4, 1e-3);
}

#[test]
fn gfnff_keeps_its_topology_until_a_bond_breaks() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::GfnFf).expect("libxtb loads");
    let methane = read_molecule("methane");
    let mut forces = vec![[0.0; 3]; methane.len()];
    xtb.energy_forces(&methane, &mut forces).expect("energy");
    xtb.energy_forces(&methane, &mut forces).expect("energy");
    assert_eq!(xtb.setups(), 1, "same geometry: no rebuild");

    // A small distortion keeps every bond.
    let mut distorted = methane.clone();
    distorted.positions[1][0] += 0.1;
    xtb.energy_forces(&distorted, &mut forces).expect("energy");
    assert_eq!(xtb.setups(), 1, "bonds unchanged: no rebuild");

    // Pull one hydrogen to 3 Å from carbon: the bond is gone, the topology is rebuilt.
    let mut broken = methane.clone();
    let carbon = broken.positions[0];
    let hydrogen = broken.positions[1];
    let direction: Vec<f64> = (0..3).map(|k| hydrogen[k] - carbon[k]).collect();
    let length = direction.iter().map(|d| d * d).sum::<f64>().sqrt();
    for k in 0..3 {
        broken.positions[1][k] = carbon[k] + 3.0 * direction[k] / length;
    }
    let persistent = xtb.energy_forces(&broken, &mut forces).expect("energy");
    assert_eq!(xtb.setups(), 2, "bond broken: rebuilt");
    let fresh = Xtb::with_method(Method::GfnFf)
        .expect("libxtb loads")
        .energy(&broken)
        .expect("energy");
    assert!(
        (persistent - fresh).abs() < 1e-9,
        "after the rebuild the energy is the fresh one: {persistent} vs {fresh} eV"
    );

    // Another molecule: rebuilt for its atoms.
    let ethane = read_molecule("ethane");
    let mut forces = vec![[0.0; 3]; ethane.len()];
    xtb.energy_forces(&ethane, &mut forces).expect("energy");
    assert_eq!(xtb.setups(), 3, "new atoms: rebuilt");
}

/// Methane with hydrogen 1 pulled to 3 Å from the carbon (its C–H bond broken).
fn methane_with_a_broken_bond() -> Structure {
    let mut broken = read_molecule("methane");
    let carbon = broken.positions[0];
    let hydrogen = broken.positions[1];
    let direction: Vec<f64> = (0..3).map(|k| hydrogen[k] - carbon[k]).collect();
    let length = direction.iter().map(|d| d * d).sum::<f64>().sqrt();
    for k in 0..3 {
        broken.positions[1][k] = carbon[k] + 3.0 * direction[k] / length;
    }
    broken
}

#[test]
fn within_a_relaxation_gfnff_keeps_the_start_topology() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::GfnFf).expect("libxtb loads");
    let methane = read_molecule("methane");
    let broken = methane_with_a_broken_bond();
    let mut forces = vec![[0.0; 3]; methane.len()];
    xtb.begin_relaxation(&methane);
    xtb.energy_forces(&methane, &mut forces).expect("energy");
    let stretched = xtb.energy_forces(&broken, &mut forces).expect("energy");
    assert_eq!(
        xtb.setups(),
        1,
        "a bond broke inside the relaxation: no rebuild"
    );

    // The same geometry in a relaxation that starts there has the broken
    // topology: another energy, from a new setup.
    xtb.begin_relaxation(&broken);
    let rebuilt = xtb.energy_forces(&broken, &mut forces).expect("energy");
    assert_eq!(xtb.setups(), 2, "a new relaxation: set up at its start");
    assert!(
        (stretched - rebuilt).abs() > 1e-3,
        "the start's topology gives another energy: {stretched} vs {rebuilt} eV"
    );
    let fresh = Xtb::with_method(Method::GfnFf)
        .expect("libxtb loads")
        .energy(&broken)
        .expect("energy");
    assert!((rebuilt - fresh).abs() < 1e-9, "{rebuilt} vs {fresh} eV");
}

#[test]
fn a_relaxation_gives_the_same_numbers_whatever_came_before() {
    if !xtb_available() {
        return;
    }
    // GFN2: the SCF would otherwise start from the previous call's density.
    for method in [Method::GfnFf, Method::Gfn2] {
        let benzene = read_molecule("benzene");
        let mut moved = benzene.clone();
        moved.positions[0][2] += 0.05;
        let run = |xtb: &Xtb| {
            xtb.begin_relaxation(&benzene);
            let mut forces = vec![[0.0; 3]; benzene.len()];
            let first = xtb.energy_forces(&benzene, &mut forces).expect("energy");
            let second = xtb.energy_forces(&moved, &mut forces).expect("energy");
            (first, second, forces)
        };
        let fresh = Xtb::with_method(method).expect("libxtb loads");
        let expected = run(&fresh);
        let used = Xtb::with_method(method).expect("libxtb loads");
        used.begin_relaxation(&moved);
        used.energy(&moved).expect("energy");
        used.energy(&methane_with_a_broken_bond())
            .expect("another molecule");
        assert_eq!(run(&used), expected, "{method}: bit for bit");
    }
}

#[test]
fn relaxations_on_two_threads_each_keep_their_own_topology() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::GfnFf).expect("libxtb loads");
    let methane = read_molecule("methane");
    let broken = methane_with_a_broken_bond();
    let alone = Xtb::with_method(Method::GfnFf).expect("libxtb loads");
    alone.begin_relaxation(&methane);
    let expected = alone.energy(&broken).expect("energy");
    xtb.begin_relaxation(&methane);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            // Another walker's relaxation from the broken geometry.
            xtb.begin_relaxation(&broken);
            xtb.energy(&broken).expect("energy");
        });
    });
    assert_eq!(xtb.energy(&broken).expect("energy"), expected);
}

#[test]
fn setup_files_go_to_the_private_scratch_directory() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::GfnFf).expect("libxtb loads");
    xtb.energy(&read_molecule("methane")).expect("energy");
    // The working directory `xtb_available` chose for this test process
    // (reading it back here could race with another test's setup).
    let working = std::env::temp_dir().join(format!("curvhop-xtb-tests-{}", std::process::id()));
    assert!(working.is_dir(), "{}", working.display());
    assert!(
        !working.join("gfnff_topo").exists(),
        "no setup file in the working directory"
    );
    let scratch = xtb.scratch_directory().to_path_buf();
    assert!(
        scratch.join("gfnff_topo").is_file(),
        "{}",
        scratch.display()
    );
    drop(xtb);
    assert!(!scratch.exists(), "removed with the model");
}

#[test]
fn a_non_persistent_model_sets_up_for_every_call() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::new(XtbOptions {
        persistent: false,
        ..XtbOptions::new(Method::GfnFf)
    })
    .expect("libxtb loads");
    let methane = read_molecule("methane");
    for _ in 0..3 {
        xtb.energy(&methane).expect("energy");
    }
    assert_eq!(xtb.setups(), 3);
}

#[test]
fn gfn2_reuses_its_wavefunction_without_changing_the_energy() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::Gfn2).expect("libxtb loads");
    let benzene = read_molecule("benzene");
    let first = xtb.energy(&benzene).expect("energy");
    let mut moved = benzene.clone();
    moved.positions[0][2] += 0.05;
    xtb.energy(&moved).expect("energy");
    let again = xtb.energy(&benzene).expect("energy");
    assert_eq!(xtb.setups(), 1);
    // Restarted from another geometry's density, the SCF converges to the
    // same energy within its tolerance.
    assert!(
        ((first - again) / HARTREE_IN_EV).abs() < 1e-6,
        "{first} vs {again} eV"
    );
}

#[test]
fn one_model_can_be_shared_between_threads() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::GfnFf).expect("libxtb loads");
    let molecules = [read_molecule("methane"), read_molecule("ethane")];
    let sequential: Vec<f64> = molecules
        .iter()
        .map(|m| {
            Xtb::with_method(Method::GfnFf)
                .expect("libxtb loads")
                .energy(m)
                .expect("energy")
        })
        .collect();
    let parallel: Vec<f64> = std::thread::scope(|scope| {
        let handles: Vec<_> = molecules
            .iter()
            .map(|m| scope.spawn(|| xtb.energy(m).expect("energy")))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("thread"))
            .collect()
    });
    for (a, b) in sequential.iter().zip(&parallel) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b} eV");
    }
}

#[test]
fn scf_non_convergence_is_an_engine_error() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::new(XtbOptions {
        max_iterations: 1,
        ..XtbOptions::new(Method::Gfn2)
    })
    .expect("libxtb loads");
    let error = xtb
        .energy(&read_molecule("retinoic_acid"))
        .expect_err("one SCF iteration cannot converge");
    match &error {
        PotentialError::Engine { model, message } => {
            assert_eq!(model, "xtb:gfn2");
            assert!(message.contains("did not converge"), "{message}");
            assert!(message.contains("max_iterations = 1"), "{message}");
        }
        other => panic!("expected an engine error, got {other:?}"),
    }
    // The model recovers: a molecule that converges in one step is not
    // needed, a fresh setup with a sane limit is.
    let sane = Xtb::with_method(Method::Gfn2).expect("libxtb loads");
    sane.energy(&water()).expect("energy");
}

#[test]
fn overlapping_atoms_are_an_engine_error_and_the_model_recovers() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::Gfn2).expect("libxtb loads");
    let mut overlapping = water();
    overlapping.positions[1] = overlapping.positions[0];
    let error = xtb
        .energy(&overlapping)
        .expect_err("atoms on top of each other");
    assert!(matches!(error, PotentialError::Engine { .. }), "{error:?}");
    xtb.energy(&water()).expect("the next call starts clean");
}

#[test]
fn slabs_need_a_three_dimensional_cell() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::Gfn1).expect("libxtb loads");
    let slab = water().with_cell(Cell::orthorhombic(6.0, 6.0, 20.0), [true, true, false]);
    let error = xtb.energy(&slab).expect_err("2-D periodicity");
    let text = error.to_string();
    assert!(
        matches!(error, PotentialError::Unsupported { .. }),
        "{text}"
    );
    assert!(text.contains("2-D periodicity"), "{text}");
    assert!(text.contains("vacuum"), "{text}");
}

#[test]
fn gfn2_and_gfnff_refuse_periodic_cells() {
    if !xtb_available() {
        return;
    }
    let crystal = water().with_cell(Cell::orthorhombic(6.0, 6.0, 6.0), [true; 3]);
    for method in [Method::Gfn2, Method::GfnFf] {
        let error = Xtb::with_method(method)
            .expect("libxtb loads")
            .energy(&crystal)
            .expect_err("no periodic GFN2/GFN-FF in libxtb 6.5");
        assert!(error.to_string().contains("gfn1 or gfn0"), "{error}");
    }
}

#[test]
fn elements_beyond_radon_and_short_buffers_are_refused() {
    if !xtb_available() {
        return;
    }
    let xtb = Xtb::with_method(Method::GfnFf).expect("libxtb loads");
    let thorium = Structure::new(vec![90, 1], vec![[0.0; 3], [2.0, 0.0, 0.0]]);
    match xtb.energy(&thorium) {
        Err(PotentialError::UnknownElement { symbol, index, .. }) => {
            assert_eq!((symbol.as_str(), index), ("Th", 0));
        }
        other => panic!("expected UnknownElement, got {other:?}"),
    }
    let mut short = vec![[0.0; 3]; 2];
    assert!(matches!(
        xtb.energy_forces(&water(), &mut short),
        Err(PotentialError::BufferLength {
            expected: 3,
            found: 2
        })
    ));
}

#[test]
fn a_missing_library_names_the_packages_to_install() {
    // Runs with or without libxtb installed.
    let error = Xtb::new(XtbOptions {
        library: Some("/nonexistent/libxtb.so.6".into()),
        ..XtbOptions::default()
    })
    .expect_err("no library there");
    assert!(
        matches!(error, XtbError::LibraryNotFound { .. }),
        "{error:?}"
    );
    let text = error.to_string();
    assert!(text.contains("/nonexistent/libxtb.so.6"), "{text}");
    assert!(text.contains("apt-get install xtb libxtb-dev"), "{text}");
    assert!(text.contains("CURVHOP_LIBXTB"), "{text}");
    let as_potential_error: PotentialError = error.into();
    assert!(matches!(as_potential_error, PotentialError::Engine { .. }));
}

#[test]
fn methods_and_options_are_checked() {
    assert_eq!("gfnff".parse::<Method>(), Ok(Method::GfnFf));
    assert_eq!(" GFN2 ".parse::<Method>(), Ok(Method::Gfn2));
    for method in Method::ALL {
        assert_eq!(method.name().parse::<Method>(), Ok(method));
    }
    let error = "gfn3".parse::<Method>().expect_err("no GFN3");
    assert!(
        error.to_string().contains("gfnff, gfn2, gfn1, gfn0"),
        "{error}"
    );
    assert_eq!(XtbOptions::default().method, Method::Gfn2);

    let bad = [
        XtbOptions {
            accuracy: Some(0.0),
            ..XtbOptions::default()
        },
        XtbOptions {
            electronic_temperature: -1.0,
            ..XtbOptions::default()
        },
        XtbOptions {
            max_iterations: 0,
            ..XtbOptions::default()
        },
        XtbOptions {
            timeout: Some(0.0),
            ..XtbOptions::default()
        },
        XtbOptions {
            timeout: Some(f64::NAN),
            ..XtbOptions::default()
        },
    ];
    for options in bad {
        assert!(
            matches!(options.validate(), Err(XtbError::InvalidOption { .. })),
            "{options:?}"
        );
        assert!(matches!(
            Xtb::new(options),
            Err(XtbError::InvalidOption { .. })
        ));
    }
}

/// The `[potential]` table of a config file.
fn parse_config(text: &str) -> Result<PotentialConfig, String> {
    #[derive(serde::Deserialize)]
    struct File {
        potential: PotentialConfig,
    }
    toml::from_str::<File>(text)
        .map(|file| file.potential)
        .map_err(|error| error.to_string())
}

#[test]
fn xtb_specs_name_a_method_and_default_to_gfn2() -> Result<(), PotentialError> {
    let expect = |spec: &str, method: Method| -> Result<(), PotentialError> {
        assert_eq!(
            PotentialConfig::from_spec(spec)?,
            PotentialConfig::Xtb(XtbOptions::new(method)),
            "{spec}"
        );
        Ok(())
    };
    expect("xtb", Method::Gfn2)?;
    expect("xtb:gfnff", Method::GfnFf)?;
    expect("XTB:GFN2", Method::Gfn2)?;
    expect("xtb:gfn1", Method::Gfn1)?;
    expect("xtb:gfn0", Method::Gfn0)?;
    match PotentialConfig::from_spec("xtb:gfn3") {
        Err(error @ PotentialError::InvalidParameter { .. }) => {
            let text = error.to_string();
            assert!(text.contains("gfn3"), "{text}");
            assert!(text.contains("gfnff, gfn2, gfn1, gfn0"), "{text}");
        }
        other => panic!("expected InvalidParameter, got {other:?}"),
    }
    assert!(PotentialConfig::KINDS.contains(&"xtb"));
    assert_eq!(PotentialConfig::from_spec("xtb")?.kind(), "xtb");
    Ok(())
}

#[test]
fn xtb_tables_parse_with_the_program_defaults() -> Result<(), String> {
    assert_eq!(
        parse_config("[potential]\nkind = \"xtb\"\n")?,
        PotentialConfig::Xtb(XtbOptions::default())
    );
    assert_eq!(
        parse_config(
            "[potential]\nkind = \"xtb\"\nmethod = \"gfn1\"\ncharge = -1\n\
             unpaired_electrons = 1\naccuracy = 0.1\nelectronic_temperature = 1000.0\n\
             max_iterations = 500\npersistent = false\nisolate = false\ntimeout = 60.0\n\
             log = \"xtb.log\"\n"
        )?,
        PotentialConfig::Xtb(XtbOptions {
            method: Method::Gfn1,
            charge: -1,
            unpaired_electrons: 1,
            accuracy: Some(0.1),
            electronic_temperature: 1000.0,
            max_iterations: 500,
            persistent: false,
            isolate: false,
            timeout: Some(60.0),
            log: Some("xtb.log".into()),
            library: None,
        })
    );
    let error =
        parse_config("[potential]\nkind = \"xtb\"\nmethod = \"gfn3\"\n").expect_err("no GFN3");
    assert!(error.contains("gfn3") && error.contains("gfnff"), "{error}");
    let error =
        parse_config("[potential]\nkind = \"xtb\"\ncharges = 1\n").expect_err("misspelt key");
    assert!(error.contains("charges"), "{error}");
    Ok(())
}

#[test]
fn building_an_xtb_config_checks_options_library_and_structure() {
    // Out-of-range options and a missing library fail without libxtb too.
    let config = PotentialConfig::Xtb(XtbOptions {
        accuracy: Some(1e6),
        ..XtbOptions::default()
    });
    match config.build(&water()) {
        Err(PotentialError::InvalidParameter { model, name, .. }) => {
            assert_eq!((model.as_str(), name.as_str()), ("xtb", "accuracy"));
        }
        Err(other) => panic!("expected InvalidParameter, got {other:?}"),
        Ok(model) => panic!("accuracy 1e6 accepted by {}", model.name()),
    }
    let config = PotentialConfig::Xtb(XtbOptions {
        library: Some("/nonexistent/libxtb.so".into()),
        ..XtbOptions::default()
    });
    let error = config.build(&water()).err().map(|e| e.to_string());
    let text = error.unwrap_or_default();
    assert!(text.contains("apt-get install xtb libxtb-dev"), "{text}");

    if !xtb_available() {
        return;
    }
    let model = PotentialConfig::from_spec("xtb:gfnff")
        .and_then(|config| config.build(&water()))
        .expect("GFN-FF for water");
    assert_eq!(model.name(), "xtb:gfnff");
    let slab = water().with_cell(Cell::orthorhombic(6.0, 6.0, 20.0), [true, true, false]);
    let error = PotentialConfig::from_spec("xtb:gfn1")
        .and_then(|config| config.build(&slab))
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(error.contains("vacuum"), "{error}");
}
