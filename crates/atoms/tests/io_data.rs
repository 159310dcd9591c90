//! Reading the ASE-written files in tests/data, and writing them back.
//!
//! Expected numbers come from ASE 3.29 (`ase.io.read`, `len(atoms)`,
//! `atoms.cell`, `atoms.pbc`, `FixAtoms` indices, `np.bincount(tags)`), run
//! once by hand on these files; they are not derived from curvhop's reader.

use std::path::PathBuf;

use curvhop_atoms::io::{ReadError, parse, read_file, read_first, to_extxyz_string};
use curvhop_atoms::{InfoValue, Structure};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name)
}

fn tag_counts(s: &Structure) -> Vec<usize> {
    let max = s.tags.iter().copied().max().unwrap_or(0).max(0) as usize;
    let mut counts = vec![0; max + 1];
    for &t in &s.tags {
        counts[t as usize] += 1;
    }
    counts
}

fn fixed_indices(s: &Structure) -> Vec<usize> {
    (0..s.len()).filter(|&i| s.fixed[i]).collect()
}

const AG_CELL: [[f64; 3]; 3] = [
    [5.784133470105959, 0.0, 0.0],
    [2.8920667350529796, 5.009206523991598, 0.0],
    [0.0, 0.0, 31.08408780295671],
];
const AU_CELL: [[f64; 3]; 3] = [
    [14.424978336205571, 0.0, 0.0],
    [7.212489168102786, 12.492397688194208, 0.0],
    [0.0, 0.0, 35.777945491468365],
];

#[test]
fn ch4_on_ag111_matches_ase() -> Result<(), ReadError> {
    let s = read_first(&data("ch4_ag111_2x2x4.extxyz"))?;
    // From ASE: 21 atoms, CH4Ag16, pbc T T F, FixAtoms on 0..=7 (tags 3, 4),
    // bincount(tags) = [5, 4, 4, 4, 4].
    assert_eq!(s.len(), 21);
    assert_eq!(s.formula(), "CH4Ag16");
    assert_eq!(s.pbc, [true, true, false]);
    assert_eq!(s.cell.map(|c| *c.vectors()), Some(AG_CELL));
    assert_eq!(fixed_indices(&s), (0..8).collect::<Vec<_>>());
    assert_eq!(tag_counts(&s), vec![5, 4, 4, 4, 4]);
    assert_eq!(&s.numbers[..2], &[47, 47]);
    assert_eq!(&s.numbers[18..], &[1, 1, 1]);
    assert_eq!(s.positions[0], [0.0, 0.0, 12.0]);
    assert_eq!(s.positions[20], [-0.26589655, 0.99233945, 21.32086636]);
    assert!(s.info.is_empty());
    Ok(())
}

#[test]
fn beta_acid_on_au111_matches_ase() -> Result<(), ReadError> {
    let s = read_first(&data("beta_acid_au111_5x5x6.extxyz"))?;
    // From ASE: 189 atoms, C15H22Au150O2, FixAtoms on 0..=149 (the whole
    // slab, tags 1 to 6), bincount(tags) = [39, 25, 25, 25, 25, 25, 25].
    assert_eq!(s.len(), 189);
    assert_eq!(s.formula(), "C15H22Au150O2");
    assert_eq!(s.pbc, [true, true, false]);
    assert_eq!(s.cell.map(|c| *c.vectors()), Some(AU_CELL));
    assert_eq!(fixed_indices(&s), (0..150).collect::<Vec<_>>());
    assert_eq!(tag_counts(&s), vec![39, 25, 25, 25, 25, 25, 25]);
    assert_eq!(s.positions[0], [1.44249783, 0.83282651, 12.0]);
    assert_eq!(s.positions[188], [13.43707832, 4.34558965, 27.34612392]);
    Ok(())
}

#[test]
fn rattled_slabs_have_no_constraints_but_keep_tags() -> Result<(), ReadError> {
    // From ASE: the rattled copies carry tags and no FixAtoms.
    let cases = [
        (
            "ch4_ag111_2x2x4_rattled0.extxyz",
            21,
            AG_CELL,
            vec![5, 4, 4, 4, 4],
            [-0.2759134, 1.02360036, 21.30330387],
        ),
        (
            "ch4_ag111_2x2x4_rattled1.extxyz",
            21,
            AG_CELL,
            vec![5, 4, 4, 4, 4],
            [-0.27989006, 1.00001781, 21.3646591],
        ),
        (
            "beta_acid_au111_5x5x6_rattled0.extxyz",
            189,
            AU_CELL,
            vec![39, 25, 25, 25, 25, 25, 25],
            [13.4994155, 4.36126569, 27.35193967],
        ),
        (
            "beta_acid_au111_5x5x6_rattled1.extxyz",
            189,
            AU_CELL,
            vec![39, 25, 25, 25, 25, 25, 25],
            [13.43516597, 4.40296086, 27.40318563],
        ),
    ];
    for (name, count, cell, tags, last) in cases {
        let frames = read_file(&data(name))?;
        assert_eq!(frames.len(), 1, "{name}");
        let s = &frames[0];
        assert_eq!(s.len(), count, "{name}");
        assert_eq!(s.pbc, [true, true, false], "{name}");
        assert_eq!(s.cell.map(|c| *c.vectors()), Some(cell), "{name}");
        assert!(fixed_indices(s).is_empty(), "{name}");
        assert_eq!(tag_counts(s), tags, "{name}");
        assert_eq!(s.positions[count - 1], last, "{name}");
    }
    Ok(())
}

#[test]
fn molecules_match_ase() -> Result<(), ReadError> {
    // From ASE: atom count, Hill formula, info['smiles'], last position.
    let cases = [
        (
            "methane.extxyz",
            5,
            "CH4",
            "C",
            [0.98615144, 0.27118183, -0.38323001],
        ),
        (
            "ethane.extxyz",
            8,
            "C2H6",
            "CC",
            [1.12438243, -0.93822124, 0.45309563],
        ),
        (
            "cyclohexane.extxyz",
            18,
            "C6H12",
            "C1CCCCC1",
            [-1.62750682, -1.78370421, 0.52728367],
        ),
        (
            "benzene.extxyz",
            12,
            "C6H6",
            "c1ccccc1",
            [-1.02773429, -2.25774974, 0.06669494],
        ),
        (
            "retinoic_acid.extxyz",
            50,
            "C20H28O2",
            "CC1=C(C(CCC1)(C)C)/C=C/C(=C/C=C/C(=C/C(=O)O)/C)/C",
            [1.02355074, -2.15057686, 1.54382881],
        ),
        (
            "beta_ionylideneacetic_acid.extxyz",
            39,
            "C15H22O2",
            "CC1=C(C(CCC1)(C)C)/C=C/C(=C/C(=O)O)/C",
            [3.23077681, 0.79793559, 0.7253274],
        ),
    ];
    for (name, count, formula, smiles, last) in cases {
        let s = read_first(&data(name))?;
        assert_eq!(s.len(), count, "{name}");
        assert_eq!(s.formula(), formula, "{name}");
        assert_eq!(s.cell, None, "{name}");
        assert_eq!(s.pbc, [false; 3], "{name}");
        assert!(fixed_indices(&s).is_empty(), "{name}");
        assert!(s.tags.iter().all(|&t| t == 0), "{name}");
        assert_eq!(
            s.info.get("smiles"),
            Some(&InfoValue::Str(smiles.into())),
            "{name}"
        );
        assert_eq!(s.positions[count - 1], last, "{name}");
    }
    Ok(())
}

#[test]
fn every_data_file_is_written_back_byte_for_byte() -> Result<(), Box<dyn std::error::Error>> {
    // ASE wrote these files; reading and writing them again must reproduce
    // ASE's text exactly (same layout, same digits, same key order).
    let directory = data("");
    let mut checked = 0;
    for entry in std::fs::read_dir(&directory)? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "extxyz") {
            let original = std::fs::read_to_string(&path)?;
            let frames = parse(&original, &path.display().to_string())?;
            assert_eq!(to_extxyz_string(&frames)?, original, "{}", path.display());
            checked += 1;
        }
    }
    assert!(checked >= 12, "only {checked} data files found");
    Ok(())
}
