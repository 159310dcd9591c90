//! `curvhop energy`: EMT against ASE's numbers, LJ and Morse on small files,
//! and bad input.

use std::path::PathBuf;

use crate::common::curvhop;

fn data(name: &str) -> String {
    format!("{}/data/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A file in the temporary directory, unique to this test process.
fn temporary(name: &str, contents: &str) -> PathBuf {
    let path =
        std::env::temp_dir().join(format!("curvhop-e2e-energy-{}-{name}", std::process::id()));
    if let Err(error) = std::fs::write(&path, contents) {
        panic!("cannot write {}: {error}", path.display());
    }
    path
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

fn failure(args: &[&str]) -> String {
    let output = curvhop(args);
    assert_eq!(
        output.status.code(),
        Some(1),
        "curvhop {args:?} should fail"
    );
    assert!(output.stdout.is_empty());
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn emt_matches_ase_on_the_reference_slabs() {
    let text = std::fs::read_to_string(data("emt_reference.json")).unwrap_or_default();
    let cases: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let cases = cases.as_array().cloned().unwrap_or_default();
    assert_eq!(cases.len(), 4);
    for case in cases {
        let file = data(case["file"].as_str().unwrap_or_default());
        let ours = json(&["energy", &file, "--potential", "emt", "--json"]);
        let energy = ours["energy"].as_f64().unwrap_or(f64::NAN);
        let reference = case["energy"].as_f64().unwrap_or(f64::NAN);
        assert!(
            (energy - reference).abs() < 1e-6,
            "{file}: {energy} vs {reference}"
        );
        let forces = ours["forces"].as_array().cloned().unwrap_or_default();
        let reference_forces = case["forces"].as_array().cloned().unwrap_or_default();
        assert_eq!(forces.len(), reference_forces.len());
        for (f, r) in forces.iter().zip(&reference_forces) {
            for k in 0..3 {
                let (a, b) = (
                    f[k].as_f64().unwrap_or(f64::NAN),
                    r[k].as_f64().unwrap_or(f64::NAN),
                );
                assert!((a - b).abs() < 1e-5, "{file}: force {a} vs {b}");
            }
        }
        assert_eq!(ours["potential"], "emt");
    }
}

#[test]
fn emt_is_the_default_for_metals_and_human_output_reads() {
    let file = data("ch4_ag111_2x2x4_rattled0.extxyz");
    let output = curvhop(&["energy", &file]);
    assert!(output.status.success());
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        text.contains("potential emt") && text.contains("energy "),
        "{text}"
    );
    assert_eq!(
        text.lines().filter(|l| l.contains(" Ag ")).count(),
        16,
        "{text}"
    );
}

#[test]
fn lennard_jones_and_morse_dimers_at_their_minima() {
    let r = 2f64.powf(1.0 / 6.0);
    let dimer = temporary("dimer.xyz", &format!("2\n\nAr 0 0 0\nAr {r} 0 0\n"));
    let path = dimer.to_string_lossy().into_owned();
    let lj = json(&["energy", &path, "--potential", "lj", "--json"]);
    assert!(
        (lj["energy"].as_f64().unwrap_or(f64::NAN) + 1.0).abs() < 1e-12,
        "{lj}"
    );
    assert!(lj["forces"][0][0].as_f64().unwrap_or(f64::NAN).abs() < 1e-10);
    // ε = 2 eV, σ = 3 Å: the energy scales with ε, the dimer is now compressed.
    let scaled = json(&[
        "energy",
        &path,
        "--potential",
        "lj",
        "--epsilon",
        "2",
        "--sigma",
        "3",
        "--json",
    ]);
    let s6 = (3.0 / r).powi(6);
    let expected = 8.0 * (s6 * s6 - s6);
    assert!(
        (scaled["energy"].as_f64().unwrap_or(f64::NAN) - expected).abs() < 1e-9 * expected.abs()
    );
    let morse = json(&[
        "energy",
        &path,
        "--potential",
        "morse",
        "--r0",
        &format!("{r}"),
        "--json",
    ]);
    assert!(
        (morse["energy"].as_f64().unwrap_or(f64::NAN) + 1.0).abs() < 1e-12,
        "{morse}"
    );
    let config = temporary(
        "morse.toml",
        "[search]\nsteps = 10\n\n[potential]\nkind = \"morse\"\nepsilon = 0.5\nr0 = 2.0\n",
    );
    let from_file = json(&[
        "energy",
        &path,
        "--config",
        &config.to_string_lossy(),
        "--json",
    ]);
    let x = (6.0f64 * (1.0 - r / 2.0)).exp();
    let expected = 0.5 * x * (x - 2.0);
    assert!((from_file["energy"].as_f64().unwrap_or(f64::NAN) - expected).abs() < 1e-12);
    let _ = std::fs::remove_file(dimer);
    let _ = std::fs::remove_file(config);
}

#[test]
fn unknown_potential_names_the_allowed_ones() {
    let error = failure(&["energy", &data("ethane.extxyz"), "--potential", "uff"]);
    assert!(error.starts_with("curvhop: error: "), "{error}");
    assert!(
        error.contains("`uff`") && error.contains("lj, morse, emt"),
        "{error}"
    );
    assert_eq!(error.lines().count(), 1, "{error}");
}

#[test]
fn element_without_emt_parameters_is_named() {
    let iron = temporary("iron.xyz", "2\n\nFe 0 0 0\nFe 2.48 0 0\n");
    let error = failure(&["energy", &iron.to_string_lossy(), "--potential", "emt"]);
    assert!(
        error.contains("emt has no parameters for element Fe (atom 0)"),
        "{error}"
    );
    // Without --potential the default does not apply either, and says what to do.
    let error = failure(&["energy", &iron.to_string_lossy()]);
    assert!(
        error.contains("Fe") && error.contains("--potential"),
        "{error}"
    );
    let _ = std::fs::remove_file(iron);
}

#[test]
fn bad_parameters_and_configs_are_errors_naming_the_key() {
    let slab = data("ch4_ag111_2x2x4.extxyz");
    let error = failure(&["energy", &slab, "--potential", "lj"]);
    assert!(
        error.contains("periodic") && error.contains("cutoff"),
        "{error}"
    );
    let error = failure(&["energy", &slab, "--potential", "emt", "--sigma", "2"]);
    assert!(error.contains("sigma") && error.contains("emt"), "{error}");
    let error = failure(&[
        "energy",
        &slab,
        "--potential",
        "lj",
        "--sigma",
        "-1",
        "--cutoff",
        "3",
    ]);
    assert!(error.contains("sigma"), "{error}");
    let config = temporary("bad.toml", "[potential]\nkind = \"lj\"\nsigmaa = 3.0\n");
    let error = failure(&["energy", &slab, "--config", &config.to_string_lossy()]);
    assert!(
        error.contains("sigmaa")
            && error.contains("bad.toml:3:")
            && error.contains("did you mean `sigma`?"),
        "{error}"
    );
    let none = temporary("none.toml", "[search]\nsteps = 3\n");
    let error = failure(&["energy", &slab, "--config", &none.to_string_lossy()]);
    assert!(error.contains("[potential]"), "{error}");
    let error = failure(&["energy", &data("no-such-file.extxyz")]);
    assert!(error.contains("no-such-file.extxyz"), "{error}");
    for path in [config, none] {
        let _ = std::fs::remove_file(path);
    }
}
