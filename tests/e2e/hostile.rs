//! Hostile structures and inputs: zero-volume and singular cells, atoms far
//! outside the cell, a single atom, all atoms fixed, overlapping atoms,
//! selections that match nothing, and a structure too large for
//! curvilinear coordinates. Each gives a correct result or a one-line error
//! with exit code 1, never a panic.

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::common::{curvhop, data};

/// A directory of its own for one test.
fn scratch(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "curvhop-e2e-hostile-{}-{label}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(error) = std::fs::create_dir_all(&dir) {
        panic!("cannot make {}: {error}", dir.display());
    }
    dir
}

fn write(path: &Path, text: &str) -> String {
    if let Err(error) = std::fs::write(path, text) {
        panic!("cannot write {}: {error}", path.display());
    }
    path.to_string_lossy().into_owned()
}

fn run(args: &[&str]) -> (Option<i32>, String) {
    let Output { status, stderr, .. } = curvhop(args);
    (status.code(), String::from_utf8_lossy(&stderr).into_owned())
}

/// `curvhop ARGS` fails with exit code 1 and one error line containing `needle`.
fn refused(args: &[&str], needle: &str) {
    let (code, stderr) = run(args);
    assert_eq!(code, Some(1), "curvhop {args:?}: {stderr}");
    assert!(
        stderr.starts_with("curvhop: error:"),
        "curvhop {args:?}: {stderr}"
    );
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "curvhop {args:?}: {stderr}"
    );
    assert!(stderr.contains(needle), "curvhop {args:?}: {stderr}");
}

/// `curvhop ARGS` succeeds.
fn succeeds(args: &[&str]) {
    let (code, stderr) = run(args);
    assert_eq!(code, Some(0), "curvhop {args:?}: {stderr}");
}

/// Every command that reads a structure, on `file`, with an LJ model.
fn commands<'a>(file: &'a str, out: &'a str) -> Vec<Vec<&'a str>> {
    let lj = ["--potential", "lj", "--cutoff", "2.5"];
    vec![
        vec!["coords", file],
        [&["energy", file][..], &lj].concat(),
        [&["relax", file][..], &lj].concat(),
        vec!["move", file, "--coords", "cartesian", "--out", out],
        vec!["move", file, "--coords", "dic", "--out", out],
        vec!["move", file, "--coords", "cdic", "--out", out],
    ]
}

#[test]
fn zero_volume_and_singular_cells_are_refused_by_every_command() {
    let dir = scratch("cells");
    let out = dir.join("moved.xyz").to_string_lossy().into_owned();
    let zero = write(
        &dir.join("zero.xyz"),
        "2\nLattice=\"0 0 0 0 0 0 0 0 0\" Properties=species:S:1:pos:R:3 pbc=\"T T T\"\nAr 0 0 0\nAr 1.1 0 0\n",
    );
    let singular = write(
        &dir.join("singular.xyz"),
        "2\nLattice=\"3 0 0 6 0 0 0 0 3\" Properties=species:S:1:pos:R:3 pbc=\"T T T\"\nAr 0 0 0\nAr 1.1 0 0\n",
    );
    for args in commands(&zero, &out) {
        refused(
            &args,
            "zero.xyz:2: axis 0 is periodic but the structure has no cell",
        );
    }
    for args in commands(&singular, &out) {
        refused(&args, "the cell is singular");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn atoms_far_outside_the_cell_give_the_results_of_the_wrapped_structure() {
    let dir = scratch("far");
    let cell = "Lattice=\"5 0 0 0 5 0 0 0 5\" Properties=species:S:1:pos:R:3 pbc=\"T T T\"";
    // Each atom a million cells away from its image in `near`.
    let far = write(
        &dir.join("far.xyz"),
        &format!("3\n{cell}\nO 5000000.0 0 0\nH 0.9572 -5000000 0\nH -0.24 0.9266 5000000.0\n"),
    );
    let near = write(
        &dir.join("near.xyz"),
        &format!("3\n{cell}\nO 0 0 0\nH 0.9572 0 0\nH -0.24 0.9266 0\n"),
    );
    let json = |args: &[&str]| -> serde_json::Value {
        let output = curvhop(args);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        match serde_json::from_slice(&output.stdout) {
            Ok(value) => value,
            Err(error) => panic!("{error}"),
        }
    };
    let (a, b) = (
        json(&["coords", &far, "--json"]),
        json(&["coords", &near, "--json"]),
    );
    assert_eq!(a["bonds"], b["bonds"]);
    let values = |v: &serde_json::Value| -> Vec<f64> {
        v["primitives"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|p| p["value"].as_f64())
            .collect()
    };
    let (va, vb) = (values(&a), values(&b));
    assert_eq!(va.len(), vb.len());
    assert!(!va.is_empty());
    // Positions of 5e6 Å carry about 1e-9 Å of rounding.
    for (x, y) in va.iter().zip(&vb) {
        assert!((x - y).abs() < 1e-6, "{va:?} vs {vb:?}");
    }
    let energy = |file: &str| {
        json(&[
            "energy",
            file,
            "--potential",
            "lj",
            "--cutoff",
            "2.5",
            "--json",
        ])["energy"]
            .as_f64()
            .unwrap_or(f64::NAN)
    };
    let (ea, eb) = (energy(&far), energy(&near));
    assert!((ea - eb).abs() < 1e-6 * eb.abs(), "{ea} vs {eb}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_atom_far_above_a_slab_ends_every_command_and_a_search() {
    // A hydrogen 10¹² Å above CH4's slab (along the open axis): the
    // minimum-image search once bounded its shifts by the whole length and
    // the search's duplicate check never returned.
    let dir = scratch("above");
    let text = match std::fs::read_to_string(data("ch4_ag111_2x2x4.extxyz")) {
        Ok(text) => text,
        Err(error) => panic!("{error}"),
    };
    let lines: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(k, line)| {
            // Line 21 is the last hydrogen: species x y z mask tag.
            if k == 20 {
                let mut fields: Vec<&str> = line.split_whitespace().collect();
                fields[3] = "1e12";
                fields.join(" ")
            } else {
                line.to_string()
            }
        })
        .collect();
    let file = write(&dir.join("above.extxyz"), &(lines.join("\n") + "\n"));
    let out = dir.join("moved.xyz").to_string_lossy().into_owned();
    for args in commands(&file, &out) {
        let (code, stderr) = run(&args);
        assert!(
            code == Some(0) || code == Some(1),
            "curvhop {args:?}: {stderr}"
        );
    }
    let config = write(
        &dir.join("search.toml"),
        &format!(
            "structure = {file:?}\nseed = 1\n\
             [potential]\nkind = \"composite\"\n\
             [[potential.parts]]\natoms = \"tag:0\"\nkind = \"valence\"\n\
             [[potential.parts]]\natoms = \"element:Ag\"\nkind = \"emt\"\n\
             [potential.coupling]\nkind = \"lj\"\n\
             [search]\nsteps = 3\nmolecules = [\"tag:0\"]\n\
             [relax]\nfmax = 0.025\n\
             [moves]\ncoords = \"cartesian\"\nstep_width = 0.4\n"
        ),
    );
    let run_dir = dir.join("run").to_string_lossy().into_owned();
    succeeds(&["search", &config, "--out", &run_dir, "--quiet"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_single_atom_and_all_atoms_fixed() {
    let dir = scratch("few");
    let out = dir.join("moved.xyz").to_string_lossy().into_owned();
    let single = write(&dir.join("single.xyz"), "1\n\nAr 0 0 0\n");
    let fixed = write(
        &dir.join("fixed.xyz"),
        "3\nProperties=species:S:1:pos:R:3:move_mask:L:1\nAr 0 0 0 F\nAr 1.1 0 0 F\nAr 0.5 0.9 0 F\n",
    );
    for file in [&single, &fixed] {
        succeeds(&["coords", file]);
        succeeds(&["energy", file, "--potential", "lj"]);
        // Nothing can move: converged at once.
        succeeds(&["relax", file, "--potential", "lj"]);
    }
    // One atom moves as a whole: Cartesian and CDIC (translations).
    succeeds(&["move", &single, "--coords", "cartesian", "--out", &out]);
    succeeds(&["move", &single, "--coords", "cdic", "--out", &out]);
    refused(
        &["move", &single, "--coords", "dic", "--out", &out],
        "no free coordinates to move",
    );
    for coords in ["cartesian", "dic", "cdic"] {
        refused(
            &["move", &fixed, "--coords", coords, "--out", &out],
            "no free coordinates to move",
        );
    }
    // A search with nothing to move is refused before it starts, not run
    // as a series of failed steps.
    for (name, coords) in [("single", "dic"), ("fixed", "dic"), ("fixed", "cartesian")] {
        let config = write(
            &dir.join(format!("{name}-{coords}.toml")),
            &format!(
                "structure = \"{name}.xyz\"\n[potential]\nkind = \"lj\"\n[search]\nsteps = 3\n[moves]\ncoords = \"{coords}\"\n"
            ),
        );
        let run_dir = dir.join(format!("{name}-{coords}-run"));
        refused(
            &[
                "search",
                &config,
                "--out",
                &run_dir.to_string_lossy(),
                "--quiet",
            ],
            "no free coordinates to move",
        );
        assert!(!run_dir.join("checkpoint.json").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn overlapping_atoms_are_named_or_give_a_finite_result() {
    let dir = scratch("overlap");
    let out = dir.join("moved.xyz").to_string_lossy().into_owned();
    let file = write(
        &dir.join("overlap.xyz"),
        "3\n\nAr 0 0 0\nAr 0 0 0\nAr 1.1 0 0\n",
    );
    refused(&["coords", &file], "atoms 0 and 1 coincide");
    refused(&["energy", &file, "--potential", "lj"], "non-finite");
    refused(&["relax", &file, "--potential", "lj"], "non-finite");
    refused(
        &["move", &file, "--coords", "dic", "--out", &out],
        "atoms 0 and 1 coincide",
    );
    refused(
        &["move", &file, "--coords", "cdic", "--out", &out],
        "atoms 0 and 1 coincide",
    );
    // A Cartesian move does not look at distances: it moves the atoms.
    succeeds(&["move", &file, "--coords", "cartesian", "--out", &out]);
    let config = write(
        &dir.join("overlap.toml"),
        "structure = \"overlap.xyz\"\n[potential]\nkind = \"lj\"\n[search]\nsteps = 3\n",
    );
    refused(
        &[
            "search",
            &config,
            "--out",
            &dir.join("run").to_string_lossy(),
            "--quiet",
        ],
        "atoms 0 and 1 coincide",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn selections_that_match_nothing() {
    let dir = scratch("empty-selection");
    let methane = data("methane.extxyz").to_string_lossy().into_owned();
    let out = dir.join("moved.xyz").to_string_lossy().into_owned();
    refused(
        &["coords", &methane, "--subsystem", "tag:7"],
        "subsystem 0 contains no free atom",
    );
    refused(
        &[
            "move",
            &methane,
            "--coords",
            "cdic",
            "--subsystem",
            "tag:7",
            "--out",
            &out,
        ],
        "subsystem 0 contains no free atom",
    );
    // Constraining no atoms constrains nothing.
    succeeds(&["coords", &methane, "--constrain", "atoms:element:Au"]);
    succeeds(&[
        "move",
        &methane,
        "--coords",
        "dic",
        "--constrain",
        "atoms:tag:7",
        "--out",
        &out,
    ]);
    let composite = write(
        &dir.join("composite.toml"),
        "[potential]\nkind = \"composite\"\n[[potential.parts]]\natoms = \"element:Au\"\nkind = \"emt\"\n[[potential.parts]]\natoms = \"all\"\nkind = \"lj\"\n",
    );
    refused(
        &["energy", &methane, "--config", &composite],
        "part 0 (emt on element:Au) selects no atoms",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_structure_too_large_for_curvilinear_coordinates_is_refused_quickly() {
    let dir = scratch("large");
    // 10⁵ atoms: 33 × 33 × 31 water molecules 3.1 Å apart.
    let mut text = String::from("101277\n\n");
    for i in 0..33 {
        for j in 0..33 {
            for k in 0..31 {
                let (x, y, z) = (3.1 * i as f64, 3.1 * j as f64, 3.1 * k as f64);
                text.push_str(&format!(
                    "O {x} {y} {z}\nH {} {y} {z}\nH {} {} {z}\n",
                    x + 0.9572,
                    x - 0.24,
                    y + 0.9266
                ));
            }
        }
    }
    let file = write(&dir.join("water100k.xyz"), &text);
    refused(
        &["coords", &file],
        "101277 atoms in one block of curvilinear coordinates: at most 2000 are supported",
    );
    // 97556 bonded copper atoms (fcc, 29³ cells): refused before their
    // primitives (millions of bends and torsions) are built.
    let a = 3.61;
    let basis = [
        [0.0, 0.0, 0.0],
        [0.5, 0.5, 0.0],
        [0.5, 0.0, 0.5],
        [0.0, 0.5, 0.5],
    ];
    let mut text = String::from("97556\n\n");
    for i in 0..29 {
        for j in 0..29 {
            for k in 0..29 {
                for b in basis {
                    let (x, y, z) = (i as f64 + b[0], j as f64 + b[1], k as f64 + b[2]);
                    text.push_str(&format!("Cu {} {} {}\n", a * x, a * y, a * z));
                }
            }
        }
    }
    let file = write(&dir.join("cu100k.xyz"), &text);
    refused(
        &["coords", &file],
        "97556 atoms in one block of curvilinear coordinates: at most 2000 are supported",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
