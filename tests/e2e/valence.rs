//! `curvhop energy` and `curvhop relax` with the valence force field and the
//! composite adsorbate model: relaxed molecules keep every bond, a C–H bond
//! stretched to 3 Å stays broken, CH4 on Ag(111) and β-ionylideneacetic acid
//! on Au(111) relax to intact physisorbed molecules with negative adsorption
//! energies, and configuration mistakes are clear errors.

use std::path::{Path, PathBuf};

use curvhop_atoms::Structure;

use crate::common::{curvhop, data};

/// A path in the temporary directory, unique to this test process.
fn temporary(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("curvhop-e2e-valence-{}-{name}", std::process::id()))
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

fn text(path: &Path) -> &str {
    match path.to_str() {
        Some(t) => t,
        None => panic!("non-UTF-8 path {}", path.display()),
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

fn number(value: &serde_json::Value, key: &str) -> f64 {
    match value[key].as_f64() {
        Some(x) => x,
        None => panic!("no number `{key}` in {value}"),
    }
}

fn failure(args: &[&str]) -> String {
    let output = curvhop(args);
    assert_eq!(
        output.status.code(),
        Some(1),
        "curvhop {args:?} should fail"
    );
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Bonded pairs among `atoms` by the connectivity rule (covalent radii + 0.5 Å).
fn bonds(s: &Structure, atoms: &[usize]) -> Vec<(usize, usize)> {
    let mut bonds = Vec::new();
    for (p, &a) in atoms.iter().enumerate() {
        for &b in &atoms[p + 1..] {
            let cutoff = s.element(a).covalent_radius + s.element(b).covalent_radius + 0.5;
            if s.distance(a, b).unwrap_or(f64::INFINITY) < cutoff {
                bonds.push((a, b));
            }
        }
    }
    bonds
}

/// Relax `file` with `potential` (`--potential NAME` or `--config FILE`
/// arguments), tightly; the JSON report and the relaxed structure.
fn relax(file: &Path, potential: &[&str], name: &str) -> (serde_json::Value, Structure) {
    let out = temporary(&format!("{name}.extxyz"));
    let mut args = vec!["relax", text(file)];
    args.extend_from_slice(potential);
    args.extend_from_slice(&[
        "--fmax",
        "0.01",
        "--steps",
        "5000",
        "--out",
        text(&out),
        "--json",
    ]);
    let report = json(&args);
    assert_eq!(report["converged"], true, "{name}: {report}");
    let relaxed = read(&out);
    let _ = std::fs::remove_file(&out);
    (report, relaxed)
}

#[test]
fn energy_with_the_valence_model_by_spec_and_by_config() {
    let file = data("retinoic_acid.extxyz");
    let by_spec = json(&["energy", text(&file), "--potential", "valence", "--json"]);
    let config = temporary("valence.toml");
    if let Err(error) = std::fs::write(&config, "[potential]\nkind = \"valence\"\n") {
        panic!("{error}");
    }
    let by_config = json(&["energy", text(&file), "--config", text(&config), "--json"]);
    let _ = std::fs::remove_file(&config);
    let energy = number(&by_spec, "energy");
    assert!(energy.is_finite() && energy > 0.0, "{by_spec}");
    assert_eq!(by_spec["energy"], by_config["energy"]);
    assert_eq!(by_spec["forces"].as_array().map(Vec::len), Some(50));
}

#[test]
fn relaxing_retinoic_and_beta_acid_keeps_every_bond() {
    for name in ["retinoic_acid", "beta_ionylideneacetic_acid"] {
        let file = data(&format!("{name}.extxyz"));
        let start = read(&file);
        let (report, relaxed) = relax(&file, &["--potential", "valence"], name);
        let all: Vec<usize> = (0..start.len()).collect();
        assert_eq!(
            bonds(&relaxed, &all),
            bonds(&start, &all),
            "{name}: {report}"
        );
        assert!(number(&report, "energy") < number(&report, "initial_energy"));
    }
}

#[test]
fn a_ch_bond_stretched_to_3_angstrom_relaxes_dissociated() {
    let start = read(&data("retinoic_acid.extxyz"));
    let all: Vec<usize> = (0..start.len()).collect();
    let reference = bonds(&start, &all);
    let Some(&(c, h)) = reference
        .iter()
        .find(|&&(a, b)| start.numbers[a] == 6 && start.numbers[b] == 1)
    else {
        panic!("no C–H bond in retinoic acid");
    };
    let mut stretched = start.clone();
    let d: [f64; 3] = std::array::from_fn(|k| start.positions[h][k] - start.positions[c][k]);
    let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    for k in 0..3 {
        stretched.positions[h][k] = start.positions[c][k] + 3.0 * d[k] / length;
    }
    let file = temporary("stretched.extxyz");
    write(&file, &stretched);
    let (_, relaxed) = relax(&file, &["--potential", "valence"], "stretched");
    let _ = std::fs::remove_file(&file);
    let after = bonds(&relaxed, &all);
    let distance = relaxed.distance(c, h).unwrap_or(0.0);
    assert!(!after.contains(&(c, h)), "C–H re-formed: {distance:.3} Å");
    assert!(distance > 2.5, "C–H {distance:.3} Å");
    // Every other bond is kept.
    let others: Vec<(usize, usize)> = reference.into_iter().filter(|&b| b != (c, h)).collect();
    assert_eq!(after, others);
}

/// The composite model of DESIGN.md: valence molecule (tag 0), EMT metal, LJ coupling.
const COMPOSITE: &str = r#"[potential]
kind = "composite"
[[potential.parts]]
atoms = "tag:0"
kind = "valence"
[[potential.parts]]
atoms = "element:METAL"
kind = "emt"
[potential.coupling]
kind = "lj"
"#;

#[test]
fn adsorbates_relax_intact_with_the_composite_model() {
    for (file, metal, bounds) in [
        ("ch4_ag111_2x2x4.extxyz", "Ag", (-1.0, -0.05)),
        ("beta_acid_au111_5x5x6.extxyz", "Au", (-6.0, -0.5)),
    ] {
        let start = read(&data(file));
        let config = temporary(&format!("{metal}.toml"));
        if let Err(error) = std::fs::write(&config, COMPOSITE.replace("METAL", metal)) {
            panic!("{error}");
        }
        let (report, relaxed) = relax(&data(file), &["--config", text(&config)], file);
        let _ = std::fs::remove_file(&config);

        let molecule: Vec<usize> = (0..start.len()).filter(|&a| start.tags[a] == 0).collect();
        let slab: Vec<usize> = (0..start.len()).filter(|&a| start.tags[a] != 0).collect();
        // Intact: the molecule's bonds are the reference's, no molecule–metal bond.
        assert_eq!(
            bonds(&relaxed, &molecule),
            bonds(&start, &molecule),
            "{file}"
        );
        let all: Vec<usize> = (0..start.len()).collect();
        let cross = bonds(&relaxed, &all)
            .into_iter()
            .filter(|&(a, b)| (start.tags[a] == 0) != (start.tags[b] == 0))
            .count();
        assert_eq!(cross, 0, "{file}: molecule bonded to the metal");
        // Adsorbed: its closest contact with the metal is a physisorption distance.
        let closest = molecule
            .iter()
            .flat_map(|&a| slab.iter().map(move |&b| (a, b)))
            .map(|(a, b)| relaxed.distance(a, b).unwrap_or(f64::INFINITY))
            .fold(f64::INFINITY, f64::min);
        assert!(
            (2.2..3.6).contains(&closest),
            "{file}: closest contact {closest:.2} Å"
        );

        // E(ads) = E(slab + molecule) − E(slab) − E(molecule), each relaxed alone.
        let slab_alone = match start.select(&slab) {
            Ok(s) => s,
            Err(error) => panic!("{error}"),
        };
        let slab_file = temporary(&format!("{metal}-slab.extxyz"));
        write(&slab_file, &slab_alone);
        let (slab_report, _) = relax(&slab_file, &["--potential", "emt"], "slab");
        let mut molecule_alone = match start.select(&molecule) {
            Ok(s) => s,
            Err(error) => panic!("{error}"),
        };
        molecule_alone.cell = None;
        molecule_alone.pbc = [false; 3];
        let molecule_file = temporary(&format!("{metal}-molecule.extxyz"));
        write(&molecule_file, &molecule_alone);
        let (molecule_report, _) = relax(&molecule_file, &["--potential", "valence"], "molecule");
        let _ = std::fs::remove_file(&slab_file);
        let _ = std::fs::remove_file(&molecule_file);
        let adsorption = number(&report, "energy")
            - number(&slab_report, "energy")
            - number(&molecule_report, "energy");
        println!("{file}: E(ads) = {adsorption:.3} eV, closest contact {closest:.2} Å");
        assert!(
            (bounds.0..bounds.1).contains(&adsorption),
            "{file}: E(ads) = {adsorption} eV"
        );
    }
}

#[test]
fn composite_mistakes_are_clear_errors() {
    let file = data("ch4_ag111_2x2x4.extxyz");
    let stderr = failure(&["energy", text(&file), "--potential", "composite"]);
    assert!(stderr.contains("--config"), "{stderr}");

    let config = temporary("misspelt.toml");
    let misspelt = COMPOSITE
        .replace("METAL", "Ag")
        .replace("kind = \"valence\"", "kind = \"valence\"\nbrake_end = 2.0");
    if let Err(error) = std::fs::write(&config, misspelt) {
        panic!("{error}");
    }
    let stderr = failure(&["energy", text(&file), "--config", text(&config)]);
    assert!(stderr.contains("brake_end"), "{stderr}");

    // A part selecting nothing (no gold here).
    let uncovered = COMPOSITE.replace("METAL", "Au");
    if let Err(error) = std::fs::write(&config, uncovered) {
        panic!("{error}");
    }
    let stderr = failure(&["energy", text(&file), "--config", text(&config)]);
    assert!(stderr.contains("selects no atoms"), "{stderr}");
    let _ = std::fs::remove_file(&config);

    // The valence model knows no silver.
    let stderr = failure(&["energy", text(&file), "--potential", "valence"]);
    assert!(stderr.contains("Ag"), "{stderr}");
}
