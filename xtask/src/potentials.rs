//! Energy + forces throughput: LJ38 and EMT on β-acid/Au(111) against ASE's
//! `LennardJones` and `EMT` in the same run, plus the direct-loop /
//! neighbour-list crossover of the pair potentials.

use anyhow::{Context, Result, ensure};
use atoms::Structure;
use potentials::{Emt, LennardJones, Potential};

use crate::bench::{Row, median_seconds, project_root, run_peer};

/// The 38-atom fcc truncated octahedron (LJ38's global-minimum motif) with
/// nearest-neighbour distance 1.1 σ: the fcc sites within √5 half lattice
/// constants of an octahedral hole.
fn lj38() -> Structure {
    let scale = 1.1 / 2f64.sqrt();
    let mut positions = Vec::new();
    for x in -2i32..=2 {
        for y in -2i32..=2 {
            for z in -2i32..=2 {
                if (x + y + z).rem_euclid(2) == 1 && x * x + y * y + z * z <= 5 {
                    positions.push([x, y, z].map(|c| f64::from(c) * scale));
                }
            }
        }
    }
    Structure::new(vec![18; positions.len()], positions)
}

/// A cluster of side³ atoms on a slightly jittered cubic lattice, spacing 1.1 σ.
fn lattice_cluster(side: usize) -> Structure {
    let mut positions = Vec::new();
    for a in 0..side {
        for b in 0..side {
            for c in 0..side {
                let jitter = 0.01 * ((a * 7 + b * 3 + c) % 5) as f64;
                positions.push([a as f64 * 1.1 + jitter, b as f64 * 1.1, c as f64 * 1.1]);
            }
        }
    }
    Structure::new(vec![18; positions.len()], positions)
}

fn per_second(case: &str, code: &str, seconds: f64) -> Row {
    Row {
        case: case.into(),
        code: code.into(),
        value: 1.0 / seconds,
        unit: "evaluations/s".into(),
    }
}

fn ratio(case: &str, what: &str, value: f64) -> Row {
    Row {
        case: case.into(),
        code: what.into(),
        value,
        unit: "×".into(),
    }
}

/// Time curvhop and ASE on the same structures.
pub fn run() -> Result<Vec<Row>> {
    let mut rows = Vec::new();

    // LJ38, exact (no cutoff): the direct loop.
    let cluster = lj38();
    let lj = LennardJones::default();
    let mut forces = vec![[0.0; 3]; cluster.len()];
    let mut lj_energy = 0.0;
    let lj_seconds = median_seconds(1.0, || {
        lj_energy = lj.energy_forces(&cluster, &mut forces).unwrap_or(f64::NAN);
    });

    // β-ionylideneacetic acid on Au(111), 189 atoms, EMT.
    let slab_path = project_root()
        .join("tests")
        .join("data")
        .join("beta_acid_au111_5x5x6.extxyz");
    let slab = atoms::io::read_first(&slab_path)?;
    let emt = Emt::new();
    let mut slab_forces = vec![[0.0; 3]; slab.len()];
    let mut emt_energy = 0.0;
    // Same positions every call: the Verlet list is reused, as ASE's is.
    let emt_seconds = median_seconds(2.0, || {
        emt_energy = emt
            .energy_forces(&slab, &mut slab_forces)
            .unwrap_or(f64::NAN);
    });
    // A fresh model every call: neighbour list and buffers built from scratch.
    let emt_cold_seconds = median_seconds(2.0, || {
        let fresh = Emt::new();
        let _ = fresh.energy_forces(&slab, &mut slab_forces);
    });

    let positions: Vec<String> = cluster
        .positions
        .iter()
        .map(|p| format!("{:.17} {:.17} {:.17}", p[0], p[1], p[2]))
        .collect();
    let input = std::env::temp_dir().join("curvhop-bench-lj38.txt");
    std::fs::write(&input, positions.join("\n"))?;
    let peer = run_peer(
        "potentials.py",
        &[
            input.to_str().context("temp path")?,
            slab_path.to_str().context("data path")?,
        ],
    )?;
    let peer: serde_json::Value = serde_json::from_str(peer.trim())?;
    let number = |key: &str| {
        peer[key]
            .as_f64()
            .with_context(|| format!("peer output {key}"))
    };
    let (ase_lj_seconds, ase_lj_energy) = (number("lj_seconds")?, number("lj_energy")?);
    let (ase_emt_seconds, ase_emt_energy) = (number("emt_seconds")?, number("emt_energy")?);
    ensure!(
        (lj_energy - ase_lj_energy).abs() < 1e-9,
        "LJ38 energies differ: curvhop {lj_energy}, ASE {ase_lj_energy}"
    );
    ensure!(
        (emt_energy - ase_emt_energy).abs() < 1e-6,
        "EMT energies differ: curvhop {emt_energy}, ASE {ase_emt_energy}"
    );

    let case = format!("LJ38 energy+forces, no cutoff (E = {lj_energy:.6} ε)");
    rows.push(per_second(&case, "curvhop", lj_seconds));
    rows.push(per_second(&case, "ASE LennardJones", ase_lj_seconds));
    rows.push(ratio(
        &case,
        "ratio curvhop / ASE",
        ase_lj_seconds / lj_seconds,
    ));
    let case = format!("β-acid on Au(111), 189 atoms, EMT energy+forces (E = {emt_energy:.6} eV)");
    rows.push(per_second(&case, "curvhop (list reused)", emt_seconds));
    rows.push(per_second(
        &case,
        "curvhop (list rebuilt every call)",
        emt_cold_seconds,
    ));
    rows.push(per_second(&case, "ASE EMT (list reused)", ase_emt_seconds));
    rows.push(ratio(
        &case,
        "ratio curvhop / ASE, list reused",
        ase_emt_seconds / emt_seconds,
    ));
    rows.push(ratio(
        &case,
        "ratio curvhop rebuilding / ASE reusing",
        ase_emt_seconds / emt_cold_seconds,
    ));

    // Where the Verlet list overtakes the direct loop (LJ, cutoff 2.5 σ).
    for side in [4, 5, 6, 7] {
        let s = lattice_cluster(side);
        let lj = LennardJones::default().with_cutoff(2.5);
        let mut forces = vec![[0.0; 3]; s.len()];
        let direct = median_seconds(0.3, || {
            let _ = lj.energy_forces_by(&s, &mut forces, false);
        });
        let listed = median_seconds(0.3, || {
            let _ = lj.energy_forces_by(&s, &mut forces, true);
        });
        let mut list = atoms::CellList::new();
        let build = median_seconds(0.3, || {
            let _ = list.build(&s, 2.8).map(|pairs| pairs.len());
        });
        let case = format!("crossover: LJ cluster of {} atoms, cutoff 2.5 σ", s.len());
        for (code, seconds) in [
            ("direct loop", direct),
            ("Verlet list reused", listed),
            ("cell-list build", build),
        ] {
            rows.push(Row {
                case: case.clone(),
                code: code.into(),
                value: seconds * 1e6,
                unit: "µs".into(),
            });
        }
    }
    Ok(rows)
}
