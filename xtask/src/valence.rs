//! The valence force field and the composite adsorbate model: energy +
//! gradient throughput on retinoic acid against RDKit's UFF and the `xtb`
//! program's GFN-FF in the same run, and the adsorption energies of CH4 on
//! Ag(111) and β-ionylideneacetic acid on Au(111) with the composite model
//! (valence molecule, EMT metal, UFF/INTERFACE Lennard-Jones coupling).

use std::path::Path;
use std::process::Command;

use anyhow::{Context, Result, bail, ensure};
use atoms::Structure;
use potentials::composite::{Composite, CouplingOptions, LennardJonesCoupling, Part};
use potentials::xtb::{Method, Xtb};
use potentials::{Emt, Potential, Valence};
use relax::{RelaxOptions, relax};

use crate::bench::{Row, median_seconds, peer_python, project_root, run_peer};

fn data(name: &str) -> std::path::PathBuf {
    project_root().join("tests").join("data").join(name)
}

fn row(case: &str, code: &str, value: f64, unit: &str) -> Row {
    Row {
        case: case.into(),
        code: code.into(),
        value,
        unit: unit.into(),
    }
}

/// RDKit in the peers' virtualenv (installed on first use: the runner's
/// default set is ASE, scipy and geomeTRIC).
fn ensure_rdkit() -> Result<()> {
    let python = peer_python()?;
    let probe = Command::new(&python)
        .args(["-c", "import rdkit"])
        .output()?;
    if !probe.status.success() {
        let status = Command::new(&python)
            .args(["-m", "pip", "install", "--quiet", "rdkit"])
            .status()
            .context("installing rdkit into the peers' virtualenv")?;
        ensure!(status.success(), "pip install rdkit failed with {status}");
    }
    Ok(())
}

/// Seconds per `xtb FILE --gfnff --grad` (one process per gradient, each in
/// a fresh directory so that no topology file is reused), or `None` without
/// the program.
fn xtb_program_seconds(molecule: &Structure) -> Result<Option<f64>> {
    if Command::new("xtb").arg("--version").output().is_err() {
        return Ok(None);
    }
    let root = std::env::temp_dir().join(format!("curvhop-bench-xtb-{}", std::process::id()));
    std::fs::create_dir_all(&root)?;
    let mut xyz = format!("{}\n\n", molecule.len());
    for (symbol, p) in molecule.symbols().iter().zip(&molecule.positions) {
        xyz.push_str(&format!(
            "{symbol} {:.10} {:.10} {:.10}\n",
            p[0], p[1], p[2]
        ));
    }
    let mut run = 0;
    let seconds = median_seconds(3.0, || {
        run += 1;
        let directory = root.join(format!("run{run}"));
        let _ = std::fs::create_dir_all(&directory);
        let _ = std::fs::write(directory.join("mol.xyz"), &xyz);
        let _ = Command::new("xtb")
            .args(["mol.xyz", "--gfnff", "--grad"])
            .current_dir(&directory)
            .env("OMP_NUM_THREADS", "1")
            .output();
    });
    let produced = root.join("run1").join("gradient").exists();
    let _ = std::fs::remove_dir_all(&root);
    if !produced {
        bail!("xtb --gfnff --grad did not write a gradient file");
    }
    Ok(Some(seconds))
}

/// User + system CPU seconds of this process so far (`/proc/self/stat`,
/// fields 14 and 15, in Linux's fixed 1/100 s ticks).
fn process_cpu_seconds() -> Result<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat")?;
    let after_name = stat.rsplit_once(')').context("/proc/self/stat")?.1;
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    let ticks: f64 = fields
        .get(11..13)
        .context("/proc/self/stat")?
        .iter()
        .map(|field| field.parse::<f64>())
        .sum::<Result<f64, _>>()?;
    Ok(ticks / 100.0)
}

/// Seconds per energy + forces call of `model` on `s`: the median wall time,
/// and the CPU time over a loop of at least `budget` seconds, which other
/// jobs' load on this shared machine does not inflate.
fn time_model(model: &dyn Potential, s: &Structure, budget: f64) -> Result<(f64, f64)> {
    let mut forces = vec![[0.0; 3]; s.len()];
    model.energy_forces(s, &mut forces)?;
    let wall = median_seconds(budget, || {
        let _ = model.energy_forces(s, &mut forces);
    });
    let start = std::time::Instant::now();
    let cpu = process_cpu_seconds()?;
    let mut calls = 0usize;
    while start.elapsed().as_secs_f64() < budget {
        model.energy_forces(s, &mut forces)?;
        calls += 1;
    }
    Ok((wall, (process_cpu_seconds()? - cpu) / calls as f64))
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

/// Relaxed energy (eV) of `s` under `potential`, tightly converged.
fn relaxed(potential: &dyn Potential, s: &Structure) -> Result<(f64, Structure, usize)> {
    let options = RelaxOptions {
        fmax: 0.005,
        max_steps: 20_000,
        ..RelaxOptions::default()
    };
    let result = relax(potential, s, &options)?;
    ensure!(result.converged, "relaxation did not converge");
    Ok((result.energy, result.structure, result.steps))
}

/// Benzene (tests/data/benzene.extxyz) lying flat 3 Å above a 4×4×4
/// Ag(111) slab made by repeating the CH4/Ag(111) file's 2×2 slab (same
/// layers, tags and fixed atoms): a case with a well-measured physisorption
/// energy.
fn benzene_on_silver() -> Result<Structure> {
    let ch4 = atoms::io::read_first(&data("ch4_ag111_2x2x4.extxyz"))?;
    let cell = ch4.cell.context("the CH4/Ag(111) file has no cell")?;
    let slab: Vec<usize> = (0..ch4.len()).filter(|&a| ch4.tags[a] != 0).collect();
    let mut numbers = Vec::new();
    let mut positions = Vec::new();
    let mut fixed = Vec::new();
    let mut tags = Vec::new();
    for i in 0..2 {
        for j in 0..2 {
            for &a in &slab {
                let p = ch4.positions[a];
                positions.push(std::array::from_fn(|x| {
                    p[x] + f64::from(i) * cell.vectors()[0][x] + f64::from(j) * cell.vectors()[1][x]
                }));
                numbers.push(ch4.numbers[a]);
                fixed.push(ch4.fixed[a]);
                tags.push(ch4.tags[a]);
            }
        }
    }
    let top = positions
        .iter()
        .map(|p| p[2])
        .fold(f64::NEG_INFINITY, f64::max);
    let benzene = atoms::io::read_first(&data("benzene.extxyz"))?;
    let carbons: Vec<usize> = (0..benzene.len())
        .filter(|&a| benzene.numbers[a] == 6)
        .collect();
    ensure!(carbons.len() == 6, "benzene.extxyz does not hold benzene");
    let centre: [f64; 3] = std::array::from_fn(|x| {
        carbons
            .iter()
            .map(|&a| benzene.positions[a][x])
            .sum::<f64>()
            / 6.0
    });
    // Ring normal from two C–C vectors, rotated onto z (Rodrigues).
    let u: [f64; 3] = std::array::from_fn(|x| {
        benzene.positions[carbons[2]][x] - benzene.positions[carbons[0]][x]
    });
    let v: [f64; 3] = std::array::from_fn(|x| {
        benzene.positions[carbons[4]][x] - benzene.positions[carbons[0]][x]
    });
    let mut n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let length = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    n = n.map(|x| x / length);
    let axis = [n[1], -n[0], 0.0];
    let sine = (axis[0] * axis[0] + axis[1] * axis[1]).sqrt();
    let cosine = n[2];
    let rotate = |p: [f64; 3]| -> [f64; 3] {
        if sine < 1e-12 {
            return p;
        }
        let k = axis.map(|x| x / sine);
        let kxp = [
            k[1] * p[2] - k[2] * p[1],
            k[2] * p[0] - k[0] * p[2],
            k[0] * p[1] - k[1] * p[0],
        ];
        let kp = k[0] * p[0] + k[1] * p[1] + k[2] * p[2];
        std::array::from_fn(|x| p[x] * cosine + kxp[x] * sine + k[x] * kp * (1.0 - cosine))
    };
    let middle: [f64; 3] = std::array::from_fn(|x| cell.vectors()[0][x] + cell.vectors()[1][x]);
    for a in 0..benzene.len() {
        let p: [f64; 3] = std::array::from_fn(|x| benzene.positions[a][x] - centre[x]);
        let q = rotate(p);
        positions.push([middle[0] + q[0], middle[1] + q[1], top + 3.0 + q[2]]);
        numbers.push(benzene.numbers[a]);
        fixed.push(false);
        tags.push(0);
    }
    let big = atoms::Cell::new([
        cell.vectors()[0].map(|x| 2.0 * x),
        cell.vectors()[1].map(|x| 2.0 * x),
        cell.vectors()[2],
    ]);
    let mut s = Structure::new(numbers, positions).with_cell(big, ch4.pbc);
    s.fixed = fixed;
    s.tags = tags;
    Ok(s)
}

/// E(ads) = E(slab + molecule) − E(slab) − E(molecule), each relaxed (the
/// molecule alone in the gas phase), with the composite model of DESIGN.md.
fn adsorption(file: &str, rows: &mut Vec<Row>, case: &str) -> Result<()> {
    let s = atoms::io::read_first(&data(file))?;
    adsorption_of(s, rows, case)
}

/// The ε factor that brings benzene/Ag(111) to its measured ≈ 0.65 eV
/// (0.65 / 1.62, the unscaled result of this group); CH4/Ag(111) and
/// β-acid/Au(111) with it are then predictions.
const CALIBRATED_EPSILON_SCALE: f64 = 0.4;

fn adsorption_of(s: Structure, rows: &mut Vec<Row>, case: &str) -> Result<()> {
    adsorption_scaled(&s, rows, case, 1.0)?;
    adsorption_scaled(&s, rows, case, CALIBRATED_EPSILON_SCALE)
}

fn adsorption_scaled(s: &Structure, rows: &mut Vec<Row>, case: &str, scale: f64) -> Result<()> {
    let s = s.clone();
    let molecule: Vec<usize> = (0..s.len()).filter(|&a| s.tags[a] == 0).collect();
    let slab: Vec<usize> = (0..s.len()).filter(|&a| s.tags[a] != 0).collect();
    let mut gas = s.select(&molecule)?;
    gas.cell = None;
    gas.pbc = [false; 3];
    let slab_alone = s.select(&slab)?;

    let valence = Valence::new(&potentials::composite::sub_structure(&s, &molecule))?;
    let options = CouplingOptions {
        epsilon_scale: scale,
        ..CouplingOptions::default()
    };
    let coupling = LennardJonesCoupling::new(&s, options)?;
    let composite = Composite::new(
        &s,
        vec![
            Part {
                label: "valence on tag:0".into(),
                atoms: molecule.clone(),
                model: Box::new(valence),
                periodic: true,
            },
            Part {
                label: "emt on the slab".into(),
                atoms: slab.clone(),
                model: Box::new(Emt::new()),
                periodic: true,
            },
        ],
        Some(coupling),
    )?;
    let (e_total, structure, steps) = relaxed(&composite, &s)?;
    let (e_slab, _, _) = relaxed(&Emt::new(), &slab_alone)?;
    let (e_molecule, _, _) = relaxed(&Valence::new(&gas)?, &gas)?;
    ensure!(
        bonds(&structure, &molecule) == bonds(&s, &molecule),
        "{case}: the molecule lost or gained a bond"
    );
    let closest = molecule
        .iter()
        .flat_map(|&a| slab.iter().map(move |&b| (a, b)))
        .map(|(a, b)| structure.distance(a, b).unwrap_or(f64::INFINITY))
        .fold(f64::INFINITY, f64::min);
    let mut forces = vec![[0.0; 3]; structure.len()];
    let terms = composite.energy_terms(&structure, &mut forces)?;
    let adsorption = e_total - e_slab - e_molecule;
    if scale != 1.0 {
        rows.push(row(
            case,
            &format!("E(ads), composite, epsilon_scale = {scale}"),
            adsorption,
            "eV",
        ));
        return Ok(());
    }
    rows.push(row(case, "E(ads), composite", adsorption, "eV"));
    rows.push(row(
        case,
        "coupling energy at the minimum",
        terms.coupling,
        "eV",
    ));
    rows.push(row(case, "closest molecule–metal distance", closest, "Å"));
    rows.push(row(
        case,
        "L-BFGS steps to fmax 0.005 eV/Å",
        steps as f64,
        "steps",
    ));
    // Throughput of the whole composite at the minimum.
    let seconds = median_seconds(1.0, || {
        let _ = composite.energy_forces(&structure, &mut forces);
    });
    rows.push(row(
        case,
        "composite energy + forces",
        1.0 / seconds,
        "evaluations/s",
    ));
    Ok(())
}

/// Time the valence model against its peers; adsorption energies.
pub fn run() -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    let path = data("retinoic_acid.extxyz");
    let molecule = atoms::io::read_first(&path)?;
    let case = "retinoic acid (50 atoms)";

    let valence = Valence::new(&molecule)?;
    let (seconds, cpu_seconds) = time_model(&valence, &molecule, 2.0)?;
    let build_seconds = median_seconds(1.0, || {
        let _ = Valence::new(&molecule);
    });
    rows.push(row(case, "curvhop valence", 1.0 / seconds, "gradients/s"));
    rows.push(row(
        case,
        "curvhop valence, CPU time",
        1.0 / cpu_seconds,
        "gradients/s",
    ));
    // GFN-FF through libxtb in-process (issue 5's target: valence ≥ 10×).
    match Xtb::with_method(Method::GfnFf) {
        Ok(xtb) => {
            // libxtb writes GFN-FF's topology files into the working
            // directory: keep them out of the repository.
            let here = std::env::current_dir()?;
            let scratch =
                std::env::temp_dir().join(format!("curvhop-bench-gfnff-{}", std::process::id()));
            std::fs::create_dir_all(&scratch)?;
            std::env::set_current_dir(&scratch)?;
            let timed = time_model(&xtb, &molecule, 3.0);
            std::env::set_current_dir(&here)?;
            let _ = std::fs::remove_dir_all(&scratch);
            let (xtb_seconds, xtb_cpu) = timed?;
            rows.push(row(
                case,
                "GFN-FF, libxtb in-process",
                1.0 / xtb_seconds,
                "gradients/s",
            ));
            rows.push(row(
                case,
                "GFN-FF, libxtb in-process, CPU time",
                1.0 / xtb_cpu,
                "gradients/s",
            ));
            rows.push(row(
                case,
                "curvhop valence / GFN-FF libxtb",
                xtb_seconds / seconds,
                "×",
            ));
            rows.push(row(
                case,
                "curvhop valence / GFN-FF libxtb, CPU time",
                xtb_cpu / cpu_seconds,
                "×",
            ));
        }
        Err(error) => println!("valence: GFN-FF rows skipped: {error}"),
    }

    ensure_rdkit()?;
    let peer = run_peer("valence.py", &[path_text(&path)?])?;
    let peer: serde_json::Value = serde_json::from_str(peer.trim())?;
    let uff_seconds = peer["uff_seconds"]
        .as_f64()
        .context("peer output uff_seconds")?;
    let rdkit = peer["rdkit"].as_str().unwrap_or("?");
    rows.push(row(
        case,
        &format!("RDKit {rdkit} UFF"),
        1.0 / uff_seconds,
        "gradients/s",
    ));
    rows.push(row(
        case,
        "curvhop valence / RDKit UFF",
        uff_seconds / seconds,
        "×",
    ));
    if let Some(xtb_seconds) = xtb_program_seconds(&molecule)? {
        rows.push(row(
            case,
            "xtb program GFN-FF (one process per gradient)",
            1.0 / xtb_seconds,
            "gradients/s",
        ));
        rows.push(row(
            case,
            "curvhop valence / xtb program GFN-FF",
            xtb_seconds / seconds,
            "×",
        ));
    }
    rows.push(row(
        case,
        "curvhop valence: build the model",
        build_seconds * 1e3,
        "ms",
    ));

    adsorption("ch4_ag111_2x2x4.extxyz", &mut rows, "CH4 on Ag(111) 2×2×4")?;
    adsorption(
        "beta_acid_au111_5x5x6.extxyz",
        &mut rows,
        "β-acid on Au(111) 5×5×6",
    )?;
    adsorption_of(benzene_on_silver()?, &mut rows, "benzene on Ag(111) 4×4×4")?;
    Ok(rows)
}

fn path_text(path: &Path) -> Result<&str> {
    path.to_str().context("non-UTF-8 path")
}
