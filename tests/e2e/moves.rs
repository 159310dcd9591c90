//! `curvhop move` and the curvilinear keys of `curvhop coords`: counts,
//! constraints, fixed atoms, reproducibility, errors.

use std::path::{Path, PathBuf};

use curvhop_atoms::Structure;
use serde_json::Value;

use crate::common::{curvhop, data};

/// A path in the temporary directory, unique to this test process.
fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("curvhop-e2e-moves-{}-{name}", std::process::id()))
}

fn read(path: &Path) -> Structure {
    match curvhop_atoms::io::read_first(path) {
        Ok(s) => s,
        Err(e) => panic!("reading {}: {e}", path.display()),
    }
}

/// Run curvhop with `args`, expecting success, and parse its JSON stdout.
fn json(args: &[&str]) -> Value {
    let output = curvhop(args);
    assert!(
        output.status.success(),
        "curvhop {args:?} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    match serde_json::from_slice(&output.stdout) {
        Ok(value) => value,
        Err(error) => panic!("curvhop {args:?} did not print JSON: {error}"),
    }
}

fn count(value: &Value) -> u64 {
    value.as_u64().unwrap_or(u64::MAX)
}

fn bonds(document: &Value) -> Vec<(usize, usize)> {
    document["bonds"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or(&[])
        .iter()
        .map(|b| {
            (
                b[0].as_u64().unwrap_or(0) as usize,
                b[1].as_u64().unwrap_or(0) as usize,
            )
        })
        .collect()
}

#[test]
fn coords_reports_dic_counts_and_constraints() {
    let file = data("retinoic_acid.extxyz");
    let file = file.to_str().unwrap_or_default();
    let plain = json(&["coords", file, "--json"]);
    assert_eq!(count(&plain["n_atoms"]), 50);
    assert_eq!(count(&plain["dic"]["count"]), 3 * 50 - 6);
    assert!(
        plain["dic"]["eigenvalue_threshold"]
            .as_f64()
            .is_some_and(|t| t > 0.0 && t < 1e-6)
    );
    let c = &plain["coordinates"];
    assert_eq!(
        [
            c["count"].clone(),
            c["translations"].clone(),
            c["rotations"].clone(),
            c["internal"].clone(),
            c["cartesian"].clone(),
            c["constrained"].clone()
        ]
        .map(|v| count(&v)),
        [144, 0, 0, 144, 0, 0]
    );
    let n_bonds = bonds(&plain).len() as u64;
    let held = json(&["coords", file, "--json", "--constrain", "stretches"]);
    assert_eq!(count(&held["dic"]["count"]), 144 - n_bonds);
    assert_eq!(count(&held["dic"]["unconstrained_count"]), 144);
    assert_eq!(count(&held["coordinates"]["constrained"]), n_bonds);
    // Text output says the same.
    let output = curvhop(&["coords", file, "--constrain", "stretches"]);
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        text.contains(&format!("DICs: {} (144 before constraints)", 144 - n_bonds)),
        "{text}"
    );
}

#[test]
fn coords_of_an_adsorbate_over_a_fixed_slab() {
    for (name, na) in [
        ("beta_acid_au111_5x5x6.extxyz", 39),
        ("ch4_ag111_2x2x4.extxyz", 5),
    ] {
        let path = data(name);
        let file = path.to_str().unwrap_or_default();
        let s = read(&path);
        let free = s.free_indices().len() as u64;
        let free_slab = free - na;
        let d = json(&["coords", file, "--json", "--subsystem", "tag:0"]);
        let c = &d["coordinates"];
        assert_eq!(count(&c["translations"]), 3, "{name}");
        assert_eq!(count(&c["rotations"]), 3, "{name}");
        assert_eq!(count(&c["internal"]), 3 * na - 6, "{name}");
        assert_eq!(count(&c["cartesian"]), 3 * free_slab, "{name}");
        assert_eq!(count(&c["count"]), 3 * free, "{name}");
        let rigid = json(&[
            "coords",
            file,
            "--json",
            "--subsystem",
            "tag:0",
            "--constrain",
            "rotations",
        ]);
        assert_eq!(count(&rigid["coordinates"]["rotations"]), 0);
        assert_eq!(count(&rigid["coordinates"]["constrained"]), 3);
    }
}

#[test]
fn coords_of_linear_molecules_count_3n_minus_5() {
    let path = scratch("co2.xyz");
    if let Err(e) = std::fs::write(&path, "3\n\nO 0 0 -1.16\nC 0 0 0\nO 0 0 1.16\n") {
        panic!("{e}");
    }
    let file = path.to_str().unwrap_or_default();
    let d = json(&["coords", file, "--json"]);
    assert_eq!(count(&d["dic"]["count"]), 4);
    let cdic = json(&["coords", file, "--json", "--subsystem", "all"]);
    assert_eq!(count(&cdic["coordinates"]["rotations"]), 2);
    assert_eq!(count(&cdic["coordinates"]["count"]), 9);
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_constrained_cdic_move_keeps_bonds_and_fixed_atoms() {
    let input = data("beta_acid_au111_5x5x6.extxyz");
    let start = read(&input);
    let file = input.to_str().unwrap_or_default();
    let bond_list = bonds(&json(&["coords", file, "--json"]));
    let out = scratch("beta.extxyz");
    let out_name = out.to_str().unwrap_or_default();
    let mut realized = 0;
    for seed in ["1", "2", "3", "4"] {
        let output = curvhop(&[
            "move",
            file,
            "--coords",
            "cdic",
            "--subsystem",
            "tag:0",
            "--constrain",
            "stretches",
            "--step-width",
            "1.0",
            "--seed",
            seed,
            "--out",
            out_name,
            "--json",
        ]);
        if !output.status.success() {
            // A step too large for the curved coordinates is reported, not faked.
            let stderr = String::from_utf8_lossy(&output.stderr);
            assert!(stderr.contains("cannot be realized"), "{stderr}");
            continue;
        }
        realized += 1;
        let report: Value = match serde_json::from_slice(&output.stdout) {
            Ok(v) => v,
            Err(e) => panic!("{e}"),
        };
        let moved = read(&out);
        for i in 0..start.len() {
            if start.fixed[i] {
                assert_eq!(moved.positions[i], start.positions[i]);
            }
        }
        assert_eq!(moved.fixed, start.fixed);
        for &(i, j) in &bond_list {
            let before = start.distance(i, j).unwrap_or(f64::NAN);
            let after = moved.distance(i, j).unwrap_or(f64::NAN);
            assert!(
                (before - after).abs() < 1e-6,
                "bond {i}-{j}: {before} → {after}"
            );
        }
        let largest = report["largest_component"].as_f64().unwrap_or(f64::NAN);
        assert!((0.5..2.0).contains(&largest), "largest component {largest}");
        assert_eq!(count(&report["moved_atoms"]), 39);
    }
    assert!(realized >= 2, "only {realized} of 4 moves realized");
    let _ = std::fs::remove_file(&out);
}

#[test]
fn same_seed_same_file_and_linear_moves_hit_the_step_width() {
    let input = data("retinoic_acid.extxyz");
    let file = input.to_str().unwrap_or_default();
    let [a, b, c] = ["a", "b", "c"].map(|n| scratch(&format!("{n}.extxyz")));
    for (path, seed) in [(&a, "7"), (&b, "7"), (&c, "8")] {
        let report = json(&[
            "move",
            file,
            "--coords",
            "dic",
            "--realize",
            "linear",
            "--step-width",
            "0.8",
            "--fraction",
            "0.5",
            "--seed",
            seed,
            "--out",
            path.to_str().unwrap_or_default(),
            "--json",
        ]);
        let largest = report["largest_component"].as_f64().unwrap_or(f64::NAN);
        assert!((largest - 0.8).abs() < 1e-12, "{largest}");
    }
    let bytes = |p: &PathBuf| std::fs::read(p).unwrap_or_default();
    assert!(!bytes(&a).is_empty());
    assert_eq!(bytes(&a), bytes(&b));
    assert_ne!(bytes(&a), bytes(&c));
    for p in [a, b, c] {
        let _ = std::fs::remove_file(p);
    }
}

#[test]
fn bad_moves_are_errors_and_write_nothing() {
    let input = data("ch4_ag111_2x2x4.extxyz");
    let file = input.to_str().unwrap_or_default();
    let out = scratch("never.extxyz");
    let out_name = out.to_str().unwrap_or_default();
    let cases: [(&[&str], &str); 4] = [
        (
            &["--coords", "cartesian", "--constrain", "stretches"],
            "needs curvilinear coordinates",
        ),
        (
            &["--coords", "cdic", "--subsystem", "tag:x"],
            "invalid atom selection `tag:x`",
        ),
        (
            &["--coords", "dic", "--fraction", "1.5"],
            "fraction must be in (0, 1]",
        ),
        (
            &["--coords", "dic", "--constrain", "stretch:0-99"],
            "stretch:0-99",
        ),
    ];
    for (extra, message) in cases {
        let mut args = vec!["move", file, "--out", out_name];
        args.extend_from_slice(extra);
        let output = curvhop(&args);
        assert_eq!(output.status.code(), Some(1), "{extra:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            stderr.starts_with("curvhop: error:") && stderr.contains(message),
            "{extra:?}: {stderr}"
        );
        assert!(!out.exists());
    }
    let output = curvhop(&["move", file, "--coords", "spherical", "--out", out_name]);
    assert_eq!(output.status.code(), Some(2));
}
