//! Optimizer tests on models with known minima; Lennard-Jones and EMT cases live in
//! `crates/search/tests/relax.rs`.

use std::sync::atomic::{AtomicUsize, Ordering};

use atoms::Structure;
use potentials::{Potential, PotentialError, check_buffer};
use proptest::prelude::*;

use super::*;

/// Harmonic tethers to reference sites plus harmonic couplings between all
/// pairs of displacements: a positive-definite quadratic with its minimum
/// (energy 0) at the reference sites.
struct Bowl {
    sites: Vec<[f64; 3]>,
    tether: Vec<f64>,
    coupling: f64,
}

impl Potential for Bowl {
    fn name(&self) -> &str {
        "bowl"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        check_buffer(structure, forces)?;
        let u: Vec<[f64; 3]> = structure
            .positions
            .iter()
            .zip(&self.sites)
            .map(|(p, s)| [p[0] - s[0], p[1] - s[1], p[2] - s[2]])
            .collect();
        let mut energy = 0.0;
        for (i, ui) in u.iter().enumerate() {
            for c in 0..3 {
                energy += 0.5 * self.tether[i] * ui[c] * ui[c];
                forces[i][c] = -self.tether[i] * ui[c];
            }
        }
        for i in 0..u.len() {
            for j in i + 1..u.len() {
                for c in 0..3 {
                    let d = u[i][c] - u[j][c];
                    energy += 0.5 * self.coupling * d * d;
                    forces[i][c] -= self.coupling * d;
                    forces[j][c] += self.coupling * d;
                }
            }
        }
        Ok(energy)
    }
}

/// A bowl whose energy turns NaN from its `after`-th evaluation on.
struct TurnsNan {
    bowl: Bowl,
    after: usize,
    calls: AtomicUsize,
}

impl Potential for TurnsNan {
    fn name(&self) -> &str {
        "turns-nan"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        let energy = self.bowl.energy_forces(structure, forces)?;
        if self.calls.fetch_add(1, Ordering::Relaxed) + 1 >= self.after {
            Ok(f64::NAN)
        } else {
            Ok(energy)
        }
    }
}

/// A constant force along x on every atom: the energy falls without bound.
struct Slope(f64);

impl Potential for Slope {
    fn name(&self) -> &str {
        "slope"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        check_buffer(structure, forces)?;
        forces.fill([self.0, 0.0, 0.0]);
        Ok(-self.0 * structure.positions.iter().map(|p| p[0]).sum::<f64>())
    }
}

/// A bowl whose forces point uphill (plus the gradient instead of minus).
struct WrongSign(Bowl);

impl Potential for WrongSign {
    fn name(&self) -> &str {
        "wrong-sign"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        let energy = self.0.energy_forces(structure, forces)?;
        forces.iter_mut().flatten().for_each(|f| *f = -*f);
        Ok(energy)
    }
}

fn bowl(n: usize) -> Bowl {
    Bowl {
        sites: (0..n)
            .map(|i| [1.5 * i as f64, (i % 2) as f64, 0.3 * (i % 3) as f64])
            .collect(),
        tether: (0..n).map(|i| 2.0 + 3.0 * (i % 4) as f64).collect(),
        coupling: 0.7,
    }
}

/// The bowl's sites displaced by a fixed pattern of up to 0.3 Å.
fn displaced_start(bowl: &Bowl) -> Structure {
    let positions = bowl
        .sites
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let t = i as f64;
            [
                s[0] + 0.3 * (1.3 * t).sin(),
                s[1] + 0.25 * (0.7 * t + 1.0).cos(),
                s[2] - 0.2 * (2.1 * t).sin(),
            ]
        })
        .collect();
    Structure::new(vec![18; bowl.sites.len()], positions)
}

fn options(optimizer: OptimizerKind, fmax: f64) -> RelaxOptions {
    RelaxOptions {
        optimizer,
        fmax,
        ..RelaxOptions::default()
    }
}

#[test]
fn every_optimizer_reaches_the_bowl_minimum() {
    let model = bowl(6);
    let start = displaced_start(&model);
    for kind in OptimizerKind::ALL {
        let relaxed = relax(&model, &start, &options(kind, 1e-6)).expect("relaxes");
        assert!(relaxed.converged, "{kind}: {relaxed:?}");
        assert!(relaxed.fmax < 1e-6, "{kind}");
        assert!(relaxed.energy < 1e-11, "{kind}: energy {}", relaxed.energy);
        for (p, s) in relaxed.structure.positions.iter().zip(&model.sites) {
            for c in 0..3 {
                assert!((p[c] - s[c]).abs() < 1e-6, "{kind}: {p:?} vs {s:?}");
            }
        }
        assert!(relaxed.evaluations > relaxed.steps, "{kind}");
        assert_eq!(relaxed.structure.energy(), Some(relaxed.energy));
    }
}

#[test]
fn reported_forces_and_fmax_belong_to_the_final_structure() {
    let model = bowl(5);
    let start = displaced_start(&model);
    for kind in OptimizerKind::ALL {
        let relaxed = relax(&model, &start, &options(kind, 1e-3)).expect("relaxes");
        let mut forces = vec![[0.0; 3]; start.len()];
        let energy = model
            .energy_forces(&relaxed.structure, &mut forces)
            .expect("energy");
        assert_eq!(energy, relaxed.energy, "{kind}");
        assert_eq!(forces, relaxed.forces, "{kind}");
        let fmax = forces
            .iter()
            .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
            .fold(0.0, f64::max);
        assert_eq!(fmax, relaxed.fmax, "{kind}");
    }
}

#[test]
fn quasi_newton_beats_fire_on_a_quadratic() {
    let model = bowl(4);
    let start = displaced_start(&model);
    let bfgs = relax(&model, &start, &options(OptimizerKind::Bfgs, 1e-8)).expect("relaxes");
    let fire = relax(&model, &start, &options(OptimizerKind::Fire, 1e-8)).expect("relaxes");
    assert!(bfgs.converged && fire.converged);
    let lbfgs = relax(&model, &start, &options(OptimizerKind::Lbfgs, 1e-8)).expect("relaxes");
    assert!(
        bfgs.steps < fire.steps,
        "bfgs {} fire {}",
        bfgs.steps,
        fire.steps
    );
    assert!(
        lbfgs.steps < fire.steps,
        "lbfgs {} fire {}",
        lbfgs.steps,
        fire.steps
    );
}

#[test]
fn all_atoms_fixed_is_converged_at_once() {
    let model = bowl(3);
    let mut start = displaced_start(&model);
    start.fixed = vec![true; 3];
    for kind in OptimizerKind::ALL {
        let relaxed = relax(&model, &start, &options(kind, 1e-3)).expect("relaxes");
        assert_eq!(
            (relaxed.steps, relaxed.evaluations, relaxed.fmax),
            (0, 1, 0.0)
        );
        assert!(relaxed.converged);
        assert_eq!(relaxed.structure.positions, start.positions);
    }
}

#[test]
fn a_converged_start_takes_no_step() {
    let model = bowl(3);
    let start = Structure::new(vec![18; 3], model.sites.clone());
    for kind in OptimizerKind::ALL {
        let relaxed = relax(&model, &start, &options(kind, 1e-3)).expect("relaxes");
        assert_eq!((relaxed.steps, relaxed.evaluations), (0, 1), "{kind}");
        assert!(relaxed.converged);
        assert_eq!(relaxed.structure.positions, start.positions);
    }
}

#[test]
fn max_steps_reached_is_not_converged() {
    let model = bowl(6);
    let start = displaced_start(&model);
    for kind in OptimizerKind::ALL {
        let options = RelaxOptions {
            max_steps: 2,
            ..options(kind, 1e-9)
        };
        let relaxed = relax(&model, &start, &options).expect("no error");
        assert!(!relaxed.converged, "{kind}");
        assert_eq!(relaxed.steps, 2, "{kind}");
        assert!(relaxed.fmax >= 1e-9);
    }
}

#[test]
fn nan_energy_is_an_error() {
    for kind in OptimizerKind::ALL {
        let model = TurnsNan {
            bowl: bowl(4),
            after: 4,
            calls: AtomicUsize::new(0),
        };
        let start = displaced_start(&model.bowl);
        let error = relax(&model, &start, &options(kind, 1e-8)).expect_err("NaN must stop it");
        assert!(
            matches!(
                error,
                RelaxError::NonFinite {
                    evaluation: 4,
                    what: "energy",
                    ..
                }
            ),
            "{kind}: {error}"
        );
    }
}

#[test]
fn energy_falling_without_bound_is_never_divergence() -> Result<(), RelaxError> {
    // A fall of any size is the relaxation working: it stops at max_steps,
    // unconverged, every step capped at max_step.
    let start = Structure::new(vec![18; 2], vec![[0.0; 3], [3.0, 0.0, 0.0]]);
    for kind in OptimizerKind::ALL {
        let options = RelaxOptions {
            divergence_per_atom: 10.0,
            max_steps: 200,
            ..options(kind, 0.01)
        };
        let relaxed = relax(&Slope(5.0), &start, &options)?;
        assert!(!relaxed.converged, "{kind}");
        assert_eq!(relaxed.steps, 200, "{kind}");
        assert!(relaxed.energy < -10.0 * 2.0, "{kind}: {}", relaxed.energy);
    }
    Ok(())
}

#[test]
fn energy_rising_past_the_limit_is_divergence() {
    // Forces that point uphill: BFGS and FIRE follow them (L-BFGS refuses
    // uphill steps, see the next test), and the energy climbs the bowl.
    let model = WrongSign(bowl(3));
    let start = displaced_start(&model.0);
    for kind in [OptimizerKind::Bfgs, OptimizerKind::Fire] {
        let options = RelaxOptions {
            divergence_per_atom: 1.0,
            ..options(kind, 1e-6)
        };
        let error = relax(&model, &start, &options).expect_err("must diverge");
        assert!(
            matches!(error, RelaxError::Diverged { energy, start_energy, .. }
                if energy - start_energy > 3.0),
            "{kind}: {error}"
        );
    }
}

#[test]
fn forces_that_contradict_the_energy_stop_lbfgs() {
    let model = WrongSign(bowl(3));
    let start = displaced_start(&model.0);
    // With no rise allowed, even the shortest trial step along the forces goes uphill.
    // No fallback: this is L-BFGS's own verdict (FIRE, following the wrong
    // forces, would then diverge: a FallbackFailed naming this first).
    let options = RelaxOptions {
        max_energy_rise: 0.0,
        fallback: Fallback::None,
        ..options(OptimizerKind::Lbfgs, 1e-6)
    };
    let error =
        relax(&model, &start, &options).expect_err("no downhill step exists along the forces");
    assert!(matches!(error, RelaxError::NoDescent { .. }), "{error}");
}

/// A dimer with an attracting pole: E = −c / (r − r₀) for r > r₀ (and its
/// mirror image inside), with exact forces. Steepest descent from r > r₀
/// runs into the pole, as L-BFGS does into the singular charges of GFN-FF's
/// electrostatics when a bond is compressed to about 40 % of its length.
struct Pole {
    strength: f64,
    r0: f64,
}

impl Potential for Pole {
    fn name(&self) -> &str {
        "pole"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        check_buffer(structure, forces)?;
        let [a, b] = [structure.positions[0], structure.positions[1]];
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let gap = r - self.r0;
        // dE/dr = c / gap²; the force on b is −dE/dr along the bond.
        let slope = self.strength / (gap * gap);
        for c in 0..3 {
            forces[1][c] = -slope * d[c] / r;
            forces[0][c] = -forces[1][c];
        }
        Ok(-self.strength / gap)
    }
}

#[test]
fn a_pole_of_the_energy_is_named_a_singularity_not_inconsistent_forces() {
    let model = Pole {
        strength: 1.0,
        r0: 0.5,
    };
    // From this start the descent stops within reach of the probe (from
    // some others, straight at the pole, it lands on it within rounding:
    // a non-finite energy, or forces of 1e31 that no step resolves).
    let start = Structure::new(vec![1, 1], vec![[0.0; 3], [0.85, 0.0, 0.0]]);
    // No fallback: the energy has no minimum, FIRE falls in as well.
    let options = RelaxOptions {
        fallback: Fallback::None,
        ..options(OptimizerKind::Lbfgs, 1e-3)
    };
    let error = relax(&model, &start, &options).expect_err("the energy has no minimum");
    assert!(
        matches!(error, RelaxError::Singularity { fmax, energy, .. }
            if fmax > 1e6 && energy < -1e3),
        "{error}"
    );
    assert!(!error.to_string().contains("do not match"), "{error}");
}

#[test]
fn bad_options_are_named() {
    let model = bowl(2);
    let start = displaced_start(&model);
    let cases: [(&str, RelaxOptions); 6] = [
        (
            "fmax",
            RelaxOptions {
                fmax: -1.0,
                ..RelaxOptions::default()
            },
        ),
        (
            "max_step",
            RelaxOptions {
                max_step: f64::NAN,
                ..RelaxOptions::default()
            },
        ),
        (
            "memory",
            RelaxOptions {
                memory: 0,
                ..RelaxOptions::default()
            },
        ),
        (
            "internal_from_fmax",
            RelaxOptions {
                internal_from_fmax: -0.1,
                ..RelaxOptions::default()
            },
        ),
        (
            "internal_from_fmax",
            RelaxOptions {
                internal_from_fmax: f64::NAN,
                ..RelaxOptions::default()
            },
        ),
        (
            "fire.dt",
            RelaxOptions {
                fire: FireOptions {
                    dt: 0.0,
                    ..FireOptions::default()
                },
                ..RelaxOptions::default()
            },
        ),
    ];
    for (name, options) in cases {
        match relax(&model, &start, &options) {
            Err(RelaxError::InvalidOption { key, .. }) => assert_eq!(key, name),
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn optimizer_names_round_trip() {
    for kind in OptimizerKind::ALL {
        assert_eq!(kind.name().parse::<OptimizerKind>(), Ok(kind));
        let json = serde_json::to_string(&kind).expect("serializes");
        assert_eq!(json, format!("\"{}\"", kind.name()));
    }
    assert!("newton".parse::<OptimizerKind>().is_err());
    let options: RelaxOptions =
        serde_json::from_str(r#"{"optimizer": "fire", "fmax": 0.01}"#).expect("parses");
    assert_eq!(options.optimizer, OptimizerKind::Fire);
    assert_eq!(options.max_steps, RelaxOptions::default().max_steps);
    assert!(serde_json::from_str::<RelaxOptions>(r#"{"fmaxx": 0.01}"#).is_err());
}

#[test]
fn observer_sees_every_step() {
    let model = bowl(4);
    let start = displaced_start(&model);
    let mut seen = Vec::new();
    let relaxed = relax_observed(
        &model,
        &start,
        &options(OptimizerKind::Lbfgs, 1e-4),
        &mut |p| seen.push((p.step, p.energy, p.fmax)),
    )
    .expect("relaxes");
    assert_eq!(seen.len(), relaxed.steps + 1);
    assert_eq!(
        seen.iter().map(|s| s.0).collect::<Vec<_>>(),
        (0..=relaxed.steps).collect::<Vec<_>>()
    );
    assert_eq!(
        seen.last().map(|s| (s.1, s.2)),
        Some((relaxed.energy, relaxed.fmax))
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// On random bowls with random fixed masks, fixed atoms keep their exact
    /// positions and free atoms reach the minimum of the remaining coordinates.
    #[test]
    fn fixed_atoms_never_move(
        n in 2usize..7,
        mask in proptest::collection::vec(any::<bool>(), 7),
        offsets in proptest::collection::vec(-0.4f64..0.4, 21),
        kind in prop_oneof![
            Just(OptimizerKind::Lbfgs),
            Just(OptimizerKind::Bfgs),
            Just(OptimizerKind::Fire),
            Just(OptimizerKind::Internal),
        ],
    ) {
        let model = bowl(n);
        let positions: Vec<[f64; 3]> = model
            .sites
            .iter()
            .enumerate()
            .map(|(i, s)| [s[0] + offsets[3 * i], s[1] + offsets[3 * i + 1], s[2] + offsets[3 * i + 2]])
            .collect();
        let mut start = Structure::new(vec![18; n], positions);
        start.fixed = mask[..n].to_vec();
        let relaxed = relax(&model, &start, &options(kind, 1e-5)).expect("relaxes");
        prop_assert!(relaxed.converged);
        for i in 0..n {
            if start.fixed[i] {
                // Bit for bit: the optimizer never writes a fixed atom.
                prop_assert_eq!(relaxed.structure.positions[i], start.positions[i]);
            } else {
                let f = relaxed.forces[i];
                prop_assert!((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt() < 1e-5);
            }
        }
    }
}

/// A single atom in a harmonic bowl around the origin with an attracting
/// point pole E = −c / |x − p| beside the way down.
struct BowlWithPole {
    pole: [f64; 3],
    strength: f64,
}

impl Potential for BowlWithPole {
    fn name(&self) -> &str {
        "bowl with a pole"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        check_buffer(structure, forces)?;
        let x = structure.positions[0];
        let d = [
            x[0] - self.pole[0],
            x[1] - self.pole[1],
            x[2] - self.pole[2],
        ];
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let k = 1.0;
        let mut energy = -self.strength / r;
        for c in 0..3 {
            energy += 0.5 * k * x[c] * x[c];
            // −∂/∂x of ½ k x² − c / r.
            forces[0][c] = -k * x[c] - self.strength * d[c] / (r * r * r);
        }
        Ok(energy)
    }
}

#[test]
fn the_fallback_steps_over_a_pole_that_lbfgs_falls_into() {
    // A pole 0.1 Å beside the straight way down from x = 4: L-BFGS's
    // backtracked steps follow the gradient into it, FIRE's inertial ones
    // pass it by (as on GFN-FF's electrostatic poles, BENCHMARKS.md, xtb).
    let model = BowlWithPole {
        pole: [1.5, 0.1, 0.0],
        strength: 0.01,
    };
    let start = Structure::new(vec![1], vec![[4.0, 0.0, 0.0]]);
    let alone = RelaxOptions {
        fallback: Fallback::None,
        ..options(OptimizerKind::Lbfgs, 1e-3)
    };
    let error = relax(&model, &start, &alone).expect_err("L-BFGS falls into the pole");
    assert!(matches!(error, RelaxError::Singularity { .. }), "{error}");

    let fire = relax(&model, &start, &options(OptimizerKind::Fire, 1e-3))
        .expect("FIRE alone steps over the pole");
    let counting = Counting {
        inner: &model,
        calls: AtomicUsize::new(0),
        limit: usize::MAX,
    };
    let relaxed = relax(&counting, &start, &options(OptimizerKind::Lbfgs, 1e-3))
        .expect("the fallback converges");
    assert!(relaxed.converged);
    assert_eq!(relaxed.fallback, Some(OptimizerKind::Fire));
    assert_eq!(relaxed.energy, fire.energy);
    assert!(
        relaxed.energy < 0.0 && relaxed.energy > -0.01,
        "{}",
        relaxed.energy
    );
    // Every evaluation of both attempts is counted, and only those.
    let calls = counting.calls.load(Ordering::Relaxed);
    assert_eq!(relaxed.evaluations, calls);
    assert!(relaxed.evaluations > fire.evaluations, "{relaxed:?}");
    assert!(relaxed.steps > fire.steps);
}

/// A model that counts its evaluations and fails after `limit` of them.
struct Counting<'a> {
    inner: &'a dyn Potential,
    calls: AtomicUsize,
    limit: usize,
}

impl Potential for Counting<'_> {
    fn name(&self) -> &str {
        "counting"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        if self.calls.fetch_add(1, Ordering::Relaxed) >= self.limit {
            return Err(PotentialError::Unsupported {
                model: "counting".into(),
                reason: "out of evaluations".into(),
            });
        }
        self.inner.energy_forces(structure, forces)
    }
}

#[test]
fn a_failed_fallback_keeps_the_first_reason() {
    let model = BowlWithPole {
        pole: [1.5, 0.1, 0.0],
        strength: 0.01,
    };
    let start = Structure::new(vec![1], vec![[4.0, 0.0, 0.0]]);
    let options = options(OptimizerKind::Lbfgs, 1e-3);
    let first = Counting {
        inner: &model,
        calls: AtomicUsize::new(0),
        limit: usize::MAX,
    };
    relax(&first, &start, &options).expect("converges with the fallback");
    // The same, with the model failing a few evaluations into the fallback.
    let lbfgs_calls = first.calls.load(Ordering::Relaxed)
        - relax(
            &model,
            &start,
            &options.clone().with_optimizer(OptimizerKind::Fire),
        )
        .map_or(0, |r| r.evaluations);
    let failing = Counting {
        inner: &model,
        calls: AtomicUsize::new(0),
        limit: lbfgs_calls + 3,
    };
    let error = relax(&failing, &start, &options).expect_err("the fallback fails");
    assert!(
        matches!(
            error,
            RelaxError::FallbackFailed {
                fallback: OptimizerKind::Fire,
                ..
            }
        ),
        "{error:?}"
    );
    let text = error.to_string();
    assert!(text.starts_with("the energy has a singularity"), "{text}");
    assert!(
        text.contains("; the fallback fire failed too: energy evaluation 4 failed"),
        "{text}"
    );
}

proptest! {
    /// The largest per-atom norm is the largest of the atoms' roots to the
    /// bit (the root is taken once, of the largest square), for any number
    /// of atoms (whole blocks of four and a remainder), NaN atoms passed over.
    #[test]
    fn largest_atom_norm_is_the_largest_root_to_the_bit(
        values in prop::collection::vec(-1e3..1e3f64, 0..40),
        nan_at in prop::option::of(0usize..40),
    ) {
        let mut v: Vec<f64> = values[..values.len() / 3 * 3].to_vec();
        if let Some(k) = nan_at.filter(|&k| k < v.len()) {
            v[k] = f64::NAN;
        }
        let expected = v
            .chunks_exact(3)
            .map(|a| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt())
            .fold(0.0, f64::max);
        prop_assert_eq!(largest_atom_norm(&v).to_bits(), expected.to_bits());
    }
}
