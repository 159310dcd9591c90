//! `curvhop relax`: a rattled LJ38 back to its global minimum, an EMT slab
//! whose fixed layers stay put, the step limit, and bad input.

use std::path::{Path, PathBuf};

use curvhop_atoms::Structure;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use crate::common::{curvhop, data};

/// LJ38's global minimum in the Cambridge Cluster Database (ε = σ = 1).
const LJ38_MINIMUM: f64 = -173.928427;

/// A path in the temporary directory, unique to this test process.
fn temporary(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("curvhop-e2e-relax-{}-{name}", std::process::id()))
}

fn write(path: &Path, structure: &Structure) {
    if let Err(error) = curvhop_atoms::io::write_file_atomic(path, std::slice::from_ref(structure))
    {
        panic!("cannot write {}: {error}", path.display());
    }
}

fn read(path: &Path) -> Structure {
    match curvhop_atoms::io::read_first(path) {
        Ok(structure) => structure,
        Err(error) => panic!("cannot read {}: {error}", path.display()),
    }
}

fn json(args: &[&str]) -> serde_json::Value {
    let output = curvhop(args);
    assert!(
        output.status.success(),
        "curvhop {args:?} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    match serde_json::from_slice(&output.stdout) {
        Ok(value) => value,
        Err(error) => panic!("{error}: {}", String::from_utf8_lossy(&output.stdout)),
    }
}

/// The fcc truncated octahedron (LJ38's global minimum motif), nearest neighbours 1.1 σ apart,
/// rattled by a seeded Gaussian of width 0.05 σ.
fn rattled_lj38() -> Structure {
    let scale = 1.1 / 2f64.sqrt();
    let mut positions = Vec::new();
    // Half-lattice-constant units: fcc sites with odd coordinate sum seen from an octahedral hole.
    for x in -2i32..=2 {
        for y in -2i32..=2 {
            for z in -2i32..=2 {
                if (x + y + z).rem_euclid(2) == 1 && x * x + y * y + z * z <= 5 {
                    positions.push([x, y, z].map(|c| c as f64 * scale));
                }
            }
        }
    }
    assert_eq!(positions.len(), 38);
    let mut rng = StdRng::seed_from_u64(2016);
    let normal = Normal::new(0.0, 0.05).unwrap_or_else(|e| panic!("{e}"));
    for p in &mut positions {
        for x in p.iter_mut() {
            *x += normal.sample(&mut rng);
        }
    }
    Structure::new(vec![18; 38], positions)
}

#[test]
fn rattled_lj38_returns_to_the_global_minimum() {
    let start = temporary("lj38.extxyz");
    let out = temporary("lj38-relaxed.extxyz");
    write(&start, &rattled_lj38());
    let start_text = start.to_string_lossy().into_owned();
    let out_text = out.to_string_lossy().into_owned();
    for optimizer in ["lbfgs", "bfgs", "fire"] {
        let report = json(&[
            "relax",
            &start_text,
            "--potential",
            "lj",
            "--fmax",
            "1e-4",
            "--optimizer",
            optimizer,
            "--out",
            &out_text,
            "--json",
        ]);
        let energy = report["energy"].as_f64().unwrap_or(f64::NAN);
        assert!(
            (energy - LJ38_MINIMUM).abs() < 1e-6,
            "{optimizer}: {energy} after {} steps",
            report["steps"]
        );
        assert_eq!(report["converged"], true, "{optimizer}: {report}");
        let fmax = report["fmax"].as_f64().unwrap_or(f64::NAN);
        assert!(fmax < 1e-4, "{optimizer}: {fmax}");
        let steps = report["steps"].as_u64().unwrap_or(0);
        let evaluations = report["evaluations"].as_u64().unwrap_or(0);
        assert!(steps > 0 && evaluations > steps, "{optimizer}: {report}");
        assert_eq!(report["optimizer"], optimizer);

        // The written structure is the minimum, with its energy in the comment line.
        let relaxed = read(&out);
        assert_eq!(relaxed.len(), 38);
        assert_eq!(relaxed.energy(), Some(energy), "{optimizer}");
        let again = json(&["energy", &out_text, "--potential", "lj", "--json"]);
        let recomputed = again["energy"].as_f64().unwrap_or(f64::NAN);
        assert!(
            (recomputed - energy).abs() < 1e-9,
            "{recomputed} vs {energy}"
        );
        assert!(again["fmax"].as_f64().unwrap_or(f64::NAN) < 1e-4);
    }
    let _ = std::fs::remove_file(&start);
    let _ = std::fs::remove_file(&out);
}

#[test]
fn fixed_slab_layers_do_not_move_and_text_output_reads() {
    // The Ag atoms of the bundled rattled CH4/Ag(111) slab, bottom two layers fixed.
    let full = read(Path::new(&data("ch4_ag111_2x2x4_rattled1.extxyz")));
    let keep: Vec<usize> = (0..full.len()).filter(|&i| full.numbers[i] == 47).collect();
    let mut slab = Structure::new(
        keep.iter().map(|&i| full.numbers[i]).collect(),
        keep.iter().map(|&i| full.positions[i]).collect(),
    );
    slab.cell = full.cell;
    slab.pbc = full.pbc;
    slab.tags = keep.iter().map(|&i| full.tags[i]).collect();
    slab.fixed = slab.tags.iter().map(|&t| t >= 3).collect();
    let start = temporary("slab.extxyz");
    let out = temporary("slab-relaxed.extxyz");
    write(&start, &slab);
    let start_text = start.to_string_lossy().into_owned();
    let out_text = out.to_string_lossy().into_owned();

    let output = curvhop(&[
        "relax",
        &start_text,
        "--potential",
        "emt",
        "--out",
        &out_text,
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(text.contains("converged  yes"), "{text}");
    assert!(text.contains("8 fixed"), "{text}");

    let start_read = read(&start);
    let relaxed = read(&out);
    assert_eq!(relaxed.fixed, start_read.fixed, "move_mask survives");
    for i in 0..relaxed.len() {
        if start_read.fixed[i] {
            assert_eq!(relaxed.positions[i], start_read.positions[i], "atom {i}");
        } else {
            assert_ne!(relaxed.positions[i], start_read.positions[i], "atom {i}");
        }
    }
    let _ = std::fs::remove_file(&start);
    let _ = std::fs::remove_file(&out);
}

#[test]
fn the_step_limit_is_not_an_error() {
    let start = temporary("lj38-limit.extxyz");
    let trajectory = temporary("lj38-limit-trajectory.extxyz");
    write(&start, &rattled_lj38());
    let start_text = start.to_string_lossy().into_owned();
    let trajectory_text = trajectory.to_string_lossy().into_owned();
    let report = json(&[
        "relax",
        &start_text,
        "--potential",
        "lj",
        "--fmax",
        "1e-6",
        "--steps",
        "3",
        "--trajectory",
        &trajectory_text,
        "--json",
    ]);
    assert_eq!(report["converged"], false);
    assert_eq!(report["steps"], 3);
    assert!(report["fmax"].as_f64().unwrap_or(0.0) >= 1e-6);
    // The start and one frame per step, each with its energy.
    let frames = curvhop_atoms::io::read_file(&trajectory).unwrap_or_default();
    assert_eq!(frames.len(), 4);
    assert_eq!(frames[0].energy(), report["initial_energy"].as_f64());
    assert_eq!(frames[3].energy(), report["energy"].as_f64());
    let _ = std::fs::remove_file(&start);
    let _ = std::fs::remove_file(&trajectory);
}

#[test]
fn bad_input_names_what_is_wrong() {
    let start = temporary("lj38-bad.extxyz");
    let out = temporary("never-written.extxyz");
    write(&start, &rattled_lj38());
    let start_text = start.to_string_lossy().into_owned();
    let out_text = out.to_string_lossy().into_owned();

    // An unknown optimizer is a usage error listing the allowed names.
    let output = curvhop(&["relax", &start_text, "--optimizer", "newton"]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("lbfgs") && stderr.contains("fire"),
        "{stderr}"
    );

    // A negative fmax names the option; nothing is written.
    let output = curvhop(&[
        "relax",
        &start_text,
        "--potential",
        "lj",
        "--fmax",
        "-1",
        "--out",
        &out_text,
    ]);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.starts_with("curvhop: error:") && stderr.contains("fmax"),
        "{stderr}"
    );
    assert!(!out.exists());

    // A missing file names the file.
    let output = curvhop(&["relax", "/nonexistent/start.extxyz", "--potential", "lj"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&output.stderr).contains("/nonexistent/start.extxyz"));

    // An unknown key in the [relax] table of a config names the key, its
    // line and the nearest valid key.
    let config = temporary("bad-relax.toml");
    let written = std::fs::write(
        &config,
        "[potential]\nkind = \"lj\"\n[relax]\noptimiser = \"fire\"\n",
    );
    assert!(written.is_ok());
    let output = curvhop(&["relax", &start_text, "--config", &config.to_string_lossy()]);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("optimiser")
            && stderr.contains(":4")
            && stderr.contains("did you mean `optimizer`?"),
        "{stderr}"
    );
    let _ = std::fs::remove_file(&start);
    let _ = std::fs::remove_file(&config);
}

#[test]
fn the_config_relax_table_chooses_the_optimizer() {
    let start = temporary("lj38-config.extxyz");
    write(&start, &rattled_lj38());
    let config = temporary("relax.toml");
    let written = std::fs::write(
        &config,
        "[potential]\nkind = \"lj\"\n[relax]\noptimizer = \"fire\"\nfmax = 0.01\n",
    );
    assert!(written.is_ok());
    let start_text = start.to_string_lossy().into_owned();
    let config_text = config.to_string_lossy().into_owned();
    let report = json(&["relax", &start_text, "--config", &config_text, "--json"]);
    assert_eq!(report["optimizer"], "fire");
    assert_eq!(report["fmax_threshold"], 0.01);
    assert_eq!(report["converged"], true);
    // A flag overrides the table.
    let report = json(&[
        "relax",
        &start_text,
        "--config",
        &config_text,
        "--optimizer",
        "bfgs",
        "--json",
    ]);
    assert_eq!(report["optimizer"], "bfgs");
    let _ = std::fs::remove_file(&start);
    let _ = std::fs::remove_file(&config);
}

#[test]
fn reference_builds_the_model_from_another_structure() {
    // The valence model takes its reference lengths and angles from the
    // structure it is built from: a search builds it from its start, so a
    // stored minimum is re-relaxed with `--reference START`.
    let start_path = data("retinoic_acid.extxyz");
    let start = start_path.to_string_lossy().into_owned();
    let mut moved = read(&start_path);
    let mut rng = StdRng::seed_from_u64(7);
    let normal = Normal::new(0.0, 0.05).unwrap_or_else(|e| panic!("{e}"));
    for p in &mut moved.positions {
        for x in p.iter_mut() {
            *x += normal.sample(&mut rng);
        }
    }
    let file = temporary("rea-moved.extxyz");
    write(&file, &moved);
    let file_text = file.to_string_lossy().into_owned();
    let relaxed = |extra: &[&str]| -> f64 {
        let mut args = vec![
            "relax",
            &file_text,
            "--potential",
            "valence",
            "--fmax",
            "1e-3",
        ];
        args.extend_from_slice(extra);
        args.push("--json");
        let report = json(&args);
        assert_eq!(report["converged"], true, "{report}");
        report["energy"].as_f64().unwrap_or(f64::NAN)
    };
    let with_start = relaxed(&["--reference", &start]);
    let own = relaxed(&[]);
    let of_start = json(&[
        "relax",
        &start,
        "--potential",
        "valence",
        "--fmax",
        "1e-3",
        "--json",
    ])["energy"]
        .as_f64()
        .unwrap_or(f64::NAN);
    // The displaced copy relaxes back into the start's minimum of the start's model …
    assert!(
        (with_start - of_start).abs() < 1e-3,
        "{with_start} vs {of_start}"
    );
    // … and into another model's minimum without --reference.
    assert!((own - with_start).abs() > 1e-2, "{own} vs {with_start}");
    // A reference with other atoms is an error naming the option.
    let output = curvhop(&[
        "relax",
        &file_text,
        "--potential",
        "valence",
        "--reference",
        &data("methane.extxyz").to_string_lossy(),
    ]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("--reference"),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let _ = std::fs::remove_file(&file);
}
