//! Helpers shared by the xtb test binaries: the shared molecules, the xtb
//! program as the reference, the skip-or-fail check and finite differences.

// Each test binary uses a subset of these helpers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use atoms::{Cell, Structure};
use curvhop_potentials::Potential;
use curvhop_potentials::xtb::{BOHR_IN_ANGSTROM, HARTREE_IN_EV, Method, Xtb, XtbOptions};

/// eV/Å per Hartree/Bohr.
pub const FORCE_UNIT: f64 = HARTREE_IN_EV / BOHR_IN_ANGSTROM;

/// The shared molecules of `tests/data` the program comparison runs on.
pub const SHARED_MOLECULES: &[&str] = &[
    "methane",
    "ethane",
    "benzene",
    "cyclohexane",
    "retinoic_acid",
    "beta_ionylideneacetic_acid",
];

pub fn data_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(format!("{name}.extxyz"))
}

/// One of the shared molecules, read with `atoms::io`.
pub fn read_molecule(name: &str) -> Structure {
    let path = data_file(name);
    atoms::io::read_first(&path)
        .unwrap_or_else(|error| panic!("reading {}: {error}", path.display()))
}

pub fn water() -> Structure {
    Structure::new(
        vec![8, 1, 1],
        // Off every symmetry plane on purpose: at a geometry with exact zero
        // coordinates (O at the origin, all z = 0) xtb 6.5.1's GFN1/GFN2
        // gradient — the program's as well as the library's — disagrees
        // with finite differences of its own energy.
        vec![
            [0.013, -0.021, 0.007],
            [0.962, 0.031, -0.018],
            [-0.228, 0.934, 0.042],
        ],
    )
}

/// Whether libxtb and the `xtb` program are both usable; prints why not.
///
/// The first call also moves this test process into a fresh directory of
/// its own, so that a setup file written into the working directory (which
/// `Xtb` must not do: it writes into its private scratch directory) would
/// show there and never in the source tree.
pub fn xtb_available() -> bool {
    static AVAILABLE: OnceLock<Result<(), String>> = OnceLock::new();
    let available = AVAILABLE.get_or_init(|| {
        let scratch =
            std::env::temp_dir().join(format!("curvhop-xtb-tests-{}", std::process::id()));
        std::fs::create_dir_all(&scratch).map_err(|e| e.to_string())?;
        std::env::set_current_dir(&scratch).map_err(|e| e.to_string())?;
        let library = Xtb::with_method(Method::GfnFf)
            .map(|_| ())
            .map_err(|e| e.to_string());
        let program = Command::new("xtb")
            .arg("--version")
            .output()
            .map_err(|e| format!("the xtb program could not be run: {e}"))
            .and_then(|output| {
                if output.status.success() {
                    Ok(())
                } else {
                    Err(format!("`xtb --version` failed: {}", output.status))
                }
            });
        library.and(program)
    });
    match available {
        Ok(()) => true,
        Err(reason) => {
            if std::env::var("CURVHOP_REQUIRE_XTB").is_ok_and(|v| v == "1") {
                panic!("CURVHOP_REQUIRE_XTB=1 but xtb is not usable: {reason}");
            }
            // Straight to stderr, past the test harness's capture, once per
            // process: the skip must be seen.
            static TOLD: std::sync::Once = std::sync::Once::new();
            TOLD.call_once(|| {
                use std::io::Write as _;
                let _ = writeln!(
                    std::io::stderr(),
                    "SKIPPED xtb tests (xtb not usable: {reason}); `apt-get install xtb libxtb-dev`, \
                     or set CURVHOP_REQUIRE_XTB=1 to fail instead"
                );
            });
            false
        }
    }
}

/// Energy (Hartree) and gradient (Hartree/Bohr) that `xtb FILE METHOD --grad` prints.
pub struct ProgramResult {
    /// Hartree.
    pub energy: f64,
    /// Hartree/Bohr, one per atom.
    pub gradient: Vec<[f64; 3]>,
}

pub fn program_flags(method: Method) -> &'static [&'static str] {
    match method {
        Method::GfnFf => &["--gfnff"],
        Method::Gfn2 => &["--gfn", "2"],
        Method::Gfn1 => &["--gfn", "1"],
        Method::Gfn0 => &["--gfn", "0"],
    }
}

/// Run the xtb program once on `structure` in a fresh directory and read its
/// `energy` and `gradient` files. Molecules go in as XYZ (Å), as a user
/// would run it; periodic cells, and molecules for GFN0-xTB, as a Turbomole
/// `coord` file (Bohr, converted with our constant): xtb 6.5.1 reading an
/// XYZ file for GFN0-xTB leaves the lattice unset and crashes or hangs in
/// `generate_wsc`.
pub fn run_program(structure: &Structure, method: Method) -> ProgramResult {
    static RUN: AtomicUsize = AtomicUsize::new(0);
    let directory = std::env::temp_dir().join(format!(
        "curvhop-xtb-program-{}-{}",
        std::process::id(),
        RUN.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&directory).expect("scratch directory");
    let symbols = structure.symbols();
    let input = if structure.is_periodic() || method == Method::Gfn0 {
        let mut text = String::from("$coord\n");
        for (p, symbol) in structure.positions.iter().zip(&symbols) {
            text += &format!(
                "{:.14} {:.14} {:.14} {}\n",
                p[0] / BOHR_IN_ANGSTROM,
                p[1] / BOHR_IN_ANGSTROM,
                p[2] / BOHR_IN_ANGSTROM,
                symbol.to_lowercase()
            );
        }
        if let Some(cell) = structure.cell.filter(|_| structure.is_periodic()) {
            text += "$periodic 3\n$lattice bohr\n";
            for vector in cell.vectors() {
                text += &format!(
                    "{:.14} {:.14} {:.14}\n",
                    vector[0] / BOHR_IN_ANGSTROM,
                    vector[1] / BOHR_IN_ANGSTROM,
                    vector[2] / BOHR_IN_ANGSTROM
                );
            }
        }
        text += "$end\n";
        std::fs::write(directory.join("coord"), text).expect("write coord");
        "coord"
    } else {
        let mut text = format!("{}\n\n", structure.len());
        for (p, symbol) in structure.positions.iter().zip(&symbols) {
            text += &format!("{symbol} {:.12} {:.12} {:.12}\n", p[0], p[1], p[2]);
        }
        std::fs::write(directory.join("input.xyz"), text).expect("write xyz");
        "input.xyz"
    };
    let mut child = Command::new("xtb")
        .arg(input)
        .args(program_flags(method))
        .arg("--grad")
        .current_dir(&directory)
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .env(
            "XTBPATH",
            std::env::var_os("XTBPATH").unwrap_or("/usr/share/xtb".into()),
        )
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("running xtb");
    // A single point of these molecules takes well under a second; a run
    // that has not finished in two minutes is hung, not slow.
    let started = Instant::now();
    while child.try_wait().expect("waiting for xtb").is_none() {
        if started.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!(
                "xtb {input} {:?} hung (killed after 120 s)",
                program_flags(method)
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let output = child.wait_with_output().expect("xtb output");
    assert!(
        output.status.success(),
        "xtb {input} {:?} failed: {}",
        program_flags(method),
        String::from_utf8_lossy(&output.stderr)
    );
    let energy_text = std::fs::read_to_string(directory.join("energy")).expect("energy file");
    let energy: f64 = energy_text
        .lines()
        .nth(1)
        .and_then(|line| line.split_whitespace().nth(1))
        .and_then(|field| field.parse().ok())
        .expect("energy in the energy file");
    let gradient_text = std::fs::read_to_string(directory.join("gradient")).expect("gradient file");
    let lines: Vec<&str> = gradient_text.lines().collect();
    let n = structure.len();
    // $grad, the cycle line, n coordinate lines, then n gradient lines.
    let gradient: Vec<[f64; 3]> = lines[2 + n..2 + 2 * n]
        .iter()
        .map(|line| {
            let values: Vec<f64> = line
                .split_whitespace()
                .map(|field| {
                    field
                        .replace(['D', 'd'], "E")
                        .parse()
                        .expect("gradient value")
                })
                .collect();
            [values[0], values[1], values[2]]
        })
        .collect();
    std::fs::remove_dir_all(&directory).expect("remove scratch directory");
    ProgramResult { energy, gradient }
}

/// Energy (Hartree) and gradient (Hartree/Bohr) from a fresh library calculator.
pub fn library_result(structure: &Structure, options: XtbOptions) -> ProgramResult {
    let xtb = Xtb::new(options).expect("libxtb loads");
    let mut forces = vec![[0.0; 3]; structure.len()];
    let energy = xtb
        .energy_forces(structure, &mut forces)
        .unwrap_or_else(|error| panic!("{}: {error}", xtb.name()));
    ProgramResult {
        energy: energy / HARTREE_IN_EV,
        gradient: forces
            .iter()
            .map(|f| f.map(|component| -component / FORCE_UNIT))
            .collect(),
    }
}

/// Largest |library − program| over the gradient components (Hartree/Bohr).
pub fn gradient_difference(library: &ProgramResult, program: &ProgramResult) -> f64 {
    library
        .gradient
        .iter()
        .flatten()
        .zip(program.gradient.iter().flatten())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

pub fn compare_with_program(name: &str, structure: &Structure, method: Method) {
    let program = run_program(structure, method);
    let library = library_result(structure, XtbOptions::new(method));
    let energy_difference = (library.energy - program.energy).abs();
    let gradient_difference = gradient_difference(&library, &program);
    eprintln!(
        "{name} {method}: E = {:.10} Eh, |ΔE| = {energy_difference:.2e} Eh, max |Δg| = {gradient_difference:.2e} Eh/Bohr",
        library.energy
    );
    assert!(
        energy_difference < 1e-6,
        "{name} {method}: library {} Eh, program {} Eh",
        library.energy,
        program.energy
    );
    assert!(
        gradient_difference < 1e-6,
        "{name} {method}: gradients differ by {gradient_difference:e} Eh/Bohr"
    );
}

/// Central differences of the energy along each coordinate of `atoms`.
pub fn check_forces(xtb: &Xtb, structure: &Structure, step: f64, tolerance: f64) {
    let mut forces = vec![[0.0; 3]; structure.len()];
    xtb.energy_forces(structure, &mut forces).expect("energy");
    for atom in 0..structure.len() {
        for k in 0..3 {
            let mut plus = structure.clone();
            plus.positions[atom][k] += step;
            let mut minus = structure.clone();
            minus.positions[atom][k] -= step;
            let difference = -(xtb.energy(&plus).expect("energy")
                - xtb.energy(&minus).expect("energy"))
                / (2.0 * step);
            assert!(
                (difference - forces[atom][k]).abs() < tolerance,
                "{}: atom {atom} axis {k}: analytic {} eV/Å, central difference {difference} eV/Å",
                xtb.name(),
                forces[atom][k]
            );
        }
    }
}

/// Water in a skewed 3-D cell, straddling the cell boundary.
pub fn periodic_water() -> Structure {
    let cell = Cell::new([[6.5, 0.0, 0.0], [1.2, 6.8, 0.0], [0.4, -0.7, 7.1]]);
    let mut structure = water().with_cell(cell, [true; 3]);
    for p in &mut structure.positions {
        p[0] -= 0.3;
    }
    structure
}
