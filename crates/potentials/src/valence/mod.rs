//! An embedded valence force field with breakable bonds, built automatically
//! from a reference structure in the spirit of UFF (Rappé et al., J. Am.
//! Chem. Soc. 114, 10024, 1992).
//!
//! # Topology
//!
//! Atoms i and j of the reference are bonded when their distance is below
//! r_cov,i + r_cov,j + 0.5 Å (ASE's covalent radii, minimum image under periodic boundaries):
//! the same rule as `internals`' connectivity, re-implemented here because
//! `potentials` depends on `atoms` only. Each atom gets a UFF type from its
//! element and coordination (four-coordinate C is C_3, three-coordinate C_2,
//! two-coordinate and linear C_1; three-coordinate N is N_R when its bond
//! angles sum to ≥ 350°, else N_3; …, see [`topology`]). The topology is fixed
//! at construction: bonds are not re-detected during a run.
//!
//! # Energy (eV)
//!
//! * **Stretch**: Morse, E = D [1 − s(r) (2e^{−αx} − e^{−2αx})], x = r − r₀,
//!   r₀ the reference length. The bond order n comes from inverting UFF's
//!   natural bond length r = r_i + r_j − λ(r_i + r_j) ln n − r_EN at r₀; D is
//!   the average bond enthalpy of the element pair at that order, or at 1
//!   for orders below 1 ([`parameters::bond_energy`]); k = 664.12 Z_i Z_j / r₀³ kcal mol⁻¹ Å⁻²
//!   and α = √(k / 2D), so the curvature at r₀ is UFF's. E = 0 at r₀ and D
//!   for a broken bond.
//! * **Bend**: UFF's harmonic cosine about the reference angle,
//!   E = K / (2 sin²θ₀) (cos θ − cos θ₀)², K from UFF's formula with the
//!   reference lengths and angle; K (1 + cos θ) for reference angles above
//!   170°.
//! * **Torsion**: UFF, E = ½ V [1 − cos(nφ₀) cos(nφ)] with n, φ₀ and V from
//!   the hybridization of the two centres (sp3–sp3 n = 3; sp2–sp2 n = 2 with
//!   V = 5 √(U_j U_k)(1 + 4.18 ln n_jk); sp3–sp2 n = 6, V = 1 kcal/mol, or
//!   n = 3, V = 2 kcal/mol next to another sp2 atom; group-16 pairs n = 2,
//!   φ₀ = 90°), V divided among the torsions about the bond. Two-coordinate O
//!   or S next to an sp2 atom counts as sp2 (conjugated).
//! * **Inversion**: at three-coordinate C_2 and planar N_R centres, three
//!   terms (each neighbour as the axis) E = ½ (K/3) (sin ω − sin ω₀)², K =
//!   6 kcal/mol (50 at a carbonyl carbon). This has UFF's curvature K/3 at
//!   ω₀ but, unlike UFF's K (1 − cos ω), a gradient that stays finite at
//!   ω = 90°.
//! * **Van der Waals**: 12-6 Lennard-Jones D_ij [(x_ij/r)¹² − 2(x_ij/r)⁶],
//!   x_ij = √(x_i x_j), D_ij = √(D_i D_j) (UFF), between atoms more than two
//!   bonds apart (1-2 and 1-3 pairs excluded, at the bonded periodic image),
//!   including periodic images, multiplied by a quintic switch from
//!   `switch_start` to `cutoff`.
//!
//! # Breaking bonds
//!
//! With the topology fixed, a bond can only break if nothing keeps pulling
//! it back. The Morse attraction is multiplied by a smooth step s(r), 1 up to
//! r₀ + `break_start` and 0 from r₀ + `break_end` on (quintic, so forces stay
//! continuous and exact): beyond that the bond costs exactly D and exerts no
//! force. Every bend, torsion and inversion is multiplied by the same s(r)
//! of each bond it contains, so a broken bond's angular terms vanish with it.
//! Torsions and inversions are also switched off smoothly as one of their bond
//! angles opens from 160° to 175°, where dihedral and out-of-plane angles
//! become undefined. The Lennard-Jones exclusions stay those of the
//! reference: a dissociated atom does not feel its former 1-2 and 1-3
//! partners.
//!
//! # Periodic structures
//!
//! Bonded terms use the minimum image of each bond vector, computed by
//! rounding fractional coordinates; that is exact while every bond is shorter
//! than half the smallest lattice-plane spacing, which construction checks
//! for the reference.

pub mod parameters;
pub mod topology;

pub(crate) mod geometry;

use std::collections::HashSet;

use atoms::{Structure, neighbour_pairs};
use serde::{Deserialize, Serialize};

use self::geometry::{
    add_to, cos_angle, cos_dihedral, dot, linearity_switch, scale, sin_out_of_plane, switch_down,
};
use self::parameters::KCAL_PER_MOL;
use self::parameters::{LINEARITY_END_DEGREES, LINEARITY_START_DEGREES};
use self::topology::{Arm, Bend, Inversion, Topology, Torsion, bond_vector, lattice_of};
use crate::{Potential, PotentialError, check_buffer};

/// Options of the valence model (the `[potential]` table with `kind = "valence"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValenceOptions {
    /// Bonded when closer than the sum of covalent radii plus this (Å).
    pub bond_tolerance: f64,
    /// A bond's attraction starts to fade at this stretch beyond r₀ (Å).
    pub break_start: f64,
    /// … and is gone, the bond broken, at this stretch (Å).
    pub break_end: f64,
    /// Van der Waals cutoff (Å).
    pub cutoff: f64,
    /// Van der Waals switching starts here (Å), reaching zero at `cutoff`.
    pub switch_start: f64,
}

impl Default for ValenceOptions {
    fn default() -> Self {
        Self {
            bond_tolerance: 0.5,
            break_start: 0.75,
            break_end: 1.5,
            cutoff: 12.0,
            switch_start: 10.0,
        }
    }
}

impl ValenceOptions {
    /// Check that every option is finite and in range.
    pub fn validate(&self) -> Result<(), PotentialError> {
        let invalid = |name: &str, reason: String| {
            Err(PotentialError::InvalidParameter {
                model: "valence".into(),
                name: name.into(),
                reason,
            })
        };
        let finite = [
            ("bond_tolerance", self.bond_tolerance),
            ("break_start", self.break_start),
            ("break_end", self.break_end),
            ("cutoff", self.cutoff),
            ("switch_start", self.switch_start),
        ];
        for (name, value) in finite {
            if !value.is_finite() || value < 0.0 {
                return invalid(name, format!("expected a finite number ≥ 0, got {value}"));
            }
        }
        if self.break_start <= 0.0 || self.break_end <= self.break_start {
            return invalid(
                "break_end",
                format!(
                    "expected 0 < break_start < break_end, got break_start = {} and break_end = {}",
                    self.break_start, self.break_end
                ),
            );
        }
        if self.cutoff <= 0.0 || self.switch_start >= self.cutoff {
            return invalid(
                "switch_start",
                format!(
                    "expected 0 ≤ switch_start < cutoff, got switch_start = {} and cutoff = {}",
                    self.switch_start, self.cutoff
                ),
            );
        }
        Ok(())
    }
}

/// The valence model's energy split by kind of term (eV).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ValenceEnergy {
    /// Bond stretches (0 at the reference lengths, D per broken bond).
    pub stretch: f64,
    /// Bends.
    pub bend: f64,
    /// Torsions.
    pub torsion: f64,
    /// Inversions.
    pub inversion: f64,
    /// Non-bonded Lennard-Jones.
    pub van_der_waals: f64,
}

impl ValenceEnergy {
    /// The total energy (eV).
    pub fn total(&self) -> f64 {
        self.stretch + self.bend + self.torsion + self.inversion + self.van_der_waals
    }
}

/// A non-bonded pair with its UFF Lennard-Jones parameters.
#[derive(Clone, Copy, Debug)]
struct NonBonded {
    a: usize,
    b: usize,
    distance: f64,
    depth: f64,
}

/// The valence force field built for one reference structure.
#[derive(Clone, Debug)]
pub struct Valence {
    options: ValenceOptions,
    topology: Topology,
    /// UFF (x_i in Å, D_i in eV) per atom.
    van_der_waals: Vec<(f64, f64)>,
    /// Every non-excluded pair a < b, for structures without periodicity.
    pairs: Vec<NonBonded>,
    /// Excluded pairs a < b, for the neighbour-list path.
    excluded: HashSet<(usize, usize)>,
    /// Linearity switch window in cos²θ.
    linearity: (f64, f64),
}

impl Valence {
    /// The model for `reference` with default options.
    pub fn new(reference: &Structure) -> Result<Self, PotentialError> {
        Self::with_options(reference, ValenceOptions::default())
    }

    /// The model for `reference` with `options`.
    pub fn with_options(
        reference: &Structure,
        options: ValenceOptions,
    ) -> Result<Self, PotentialError> {
        options.validate()?;
        let topology = Topology::build(reference, options.bond_tolerance)?;
        let van_der_waals: Vec<(f64, f64)> = topology
            .types
            .iter()
            .map(|t| (t.vdw_distance, t.vdw_depth * KCAL_PER_MOL))
            .collect();
        let excluded: HashSet<(usize, usize)> = topology
            .exclusions
            .iter()
            .map(|e| (e.a.min(e.b), e.a.max(e.b)))
            .collect();
        let n = topology.len();
        let mut pairs = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                if excluded.contains(&(a, b)) {
                    continue;
                }
                let (xa, da) = van_der_waals[a];
                let (xb, db) = van_der_waals[b];
                pairs.push(NonBonded {
                    a,
                    b,
                    distance: (xa * xb).sqrt(),
                    depth: (da * db).sqrt(),
                });
            }
        }
        let start = LINEARITY_START_DEGREES.to_radians().cos().powi(2);
        let end = LINEARITY_END_DEGREES.to_radians().cos().powi(2);
        Ok(Self {
            options,
            topology,
            van_der_waals,
            pairs,
            excluded,
            linearity: (start, end),
        })
    }

    /// The topology (bonds, bends, torsions, inversions, exclusions) and its parameters.
    pub fn topology(&self) -> &Topology {
        &self.topology
    }

    /// The options the model was built with.
    pub fn options(&self) -> &ValenceOptions {
        &self.options
    }

    /// The energy split by kind of term (eV), writing the forces (eV/Å) into `forces`.
    pub fn energy_terms(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<ValenceEnergy, PotentialError> {
        check_buffer(structure, forces)?;
        self.check_structure(structure)?;
        let images = lattice_of(structure, self.name())?;
        forces.fill([0.0; 3]);
        let positions = &structure.positions;
        let topology = &self.topology;
        let mut energy = ValenceEnergy::default();

        let (stretch, mut bonds) = self.stretch_terms(positions, images.as_ref());
        energy.stretch = stretch;
        energy.bend = bend_terms(&topology.bends, &mut bonds);
        energy.torsion = torsion_terms(&topology.torsions, self.linearity, &mut bonds);
        energy.inversion = inversion_terms(&topology.inversions, self.linearity, &mut bonds);
        let BondTerms {
            shifts, gradient, ..
        } = bonds;

        // Scatter bond-vector gradients: the vector is r_j − r_i.
        for (b, bond) in topology.bonds.iter().enumerate() {
            let g = gradient[b];
            add_to(&mut forces[bond.i], g);
            add_to(&mut forces[bond.j], scale(g, -1.0));
        }

        // Non-bonded.
        energy.van_der_waals = match &images {
            None => self.van_der_waals_open(positions, forces),
            Some(_) => self.van_der_waals_periodic(structure, &shifts, forces)?,
        };

        let total = energy.total();
        if !total.is_finite() || forces.iter().flatten().any(|f| !f.is_finite()) {
            return Err(PotentialError::NonFinite {
                model: self.name().into(),
            });
        }
        Ok(energy)
    }

    /// The Morse stretches with their breaking switches: their energy (eV)
    /// and the bond vectors, switches and dE/d(bond vector) the angle terms
    /// build on.
    fn stretch_terms(
        &self,
        positions: &[[f64; 3]],
        images: Option<&atoms::Lattice>,
    ) -> (f64, BondTerms) {
        let mut energy = 0.0;
        let nb = self.topology.bonds.len();
        let mut vectors = Vec::with_capacity(nb);
        let mut lengths = Vec::with_capacity(nb);
        let mut shifts = Vec::with_capacity(nb);
        let mut switches = Vec::with_capacity(nb);
        let mut gradient = vec![[0.0; 3]; nb];
        for (b, bond) in self.topology.bonds.iter().enumerate() {
            let (d, shift) = bond_vector(positions, bond.i, bond.j, images);
            let r = dot(d, d).sqrt();
            let (s, ds) = switch_down(
                r,
                bond.length + self.options.break_start,
                bond.length + self.options.break_end,
            );
            let x = r - bond.length;
            let e1 = (-bond.alpha * x).exp();
            let binding = 2.0 * e1 - e1 * e1;
            let binding_slope = 2.0 * bond.alpha * (e1 * e1 - e1);
            energy += bond.depth * (1.0 - s * binding);
            let de_dr = -bond.depth * (ds * binding + s * binding_slope);
            gradient[b] = scale(d, de_dr / r);
            vectors.push(d);
            lengths.push(r);
            shifts.push(shift);
            switches.push((s, ds));
        }
        let bonds = BondTerms {
            vectors,
            lengths,
            shifts,
            switches,
            gradient,
        };
        (energy, bonds)
    }

    /// The structure must have the reference's atoms in the reference's order.
    fn check_structure(&self, structure: &Structure) -> Result<(), PotentialError> {
        if structure.numbers != self.topology.numbers {
            return Err(PotentialError::Unsupported {
                model: self.name().into(),
                reason: format!(
                    "the model was built for {} atoms ({}) and is given {} ({}); build it from this structure",
                    self.topology.len(),
                    atoms::structure::formula_of(self.topology.numbers.iter().copied()),
                    structure.len(),
                    structure.formula()
                ),
            });
        }
        Ok(())
    }

    /// Lennard-Jones energy and forces over the precomputed pair list (no periodicity).
    fn van_der_waals_open(&self, positions: &[[f64; 3]], forces: &mut [[f64; 3]]) -> f64 {
        let cutoff2 = self.options.cutoff * self.options.cutoff;
        let mut energy = 0.0;
        for pair in &self.pairs {
            let (pa, pb) = (positions[pair.a], positions[pair.b]);
            let d = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
            let r2 = dot(d, d);
            if r2 >= cutoff2 {
                continue;
            }
            let (e, de_dr) = self.lennard_jones(r2, pair.distance, pair.depth);
            energy += e;
            let g = scale(d, de_dr / r2.sqrt());
            add_to(&mut forces[pair.a], g);
            add_to(&mut forces[pair.b], scale(g, -1.0));
        }
        energy
    }

    /// Lennard-Jones energy and forces over a neighbour list with periodic
    /// images, excluding each 1-2 and 1-3 pair at its bonded image only.
    fn van_der_waals_periodic(
        &self,
        structure: &Structure,
        shifts: &[[i32; 3]],
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        let mut excluded_images: HashSet<(usize, usize, [i32; 3])> = HashSet::new();
        for exclusion in &self.topology.exclusions {
            let mut shift = [0i32; 3];
            for arm in &exclusion.path {
                let s = shifts[arm.bond];
                let sign = if arm.sign > 0.0 { 1 } else { -1 };
                for k in 0..3 {
                    shift[k] += sign * s[k];
                }
            }
            let key = if exclusion.a < exclusion.b {
                (exclusion.a, exclusion.b, shift)
            } else {
                (exclusion.b, exclusion.a, shift.map(|x| -x))
            };
            excluded_images.insert(key);
        }
        let pairs = neighbour_pairs(structure, self.options.cutoff).map_err(|error| {
            PotentialError::Unsupported {
                model: self.name().into(),
                reason: error.to_string(),
            }
        })?;
        let mut energy = 0.0;
        for pair in pairs {
            if pair.i != pair.j
                && self.excluded.contains(&(pair.i, pair.j))
                && excluded_images.contains(&(pair.i, pair.j, pair.shift))
            {
                continue;
            }
            let (xa, da) = self.van_der_waals[pair.i];
            let (xb, db) = self.van_der_waals[pair.j];
            let r2 = pair.distance * pair.distance;
            let (e, de_dr) = self.lennard_jones(r2, (xa * xb).sqrt(), (da * db).sqrt());
            energy += e;
            let g = scale(pair.vector, de_dr / pair.distance);
            add_to(&mut forces[pair.i], g);
            add_to(&mut forces[pair.j], scale(g, -1.0));
        }
        Ok(energy)
    }

    /// Switched 12-6 energy (eV) and dE/dr (eV/Å) at squared distance `r2`.
    #[inline]
    fn lennard_jones(&self, r2: f64, distance: f64, depth: f64) -> (f64, f64) {
        lennard_jones_switched(
            r2,
            distance,
            depth,
            self.options.switch_start,
            self.options.cutoff,
        )
    }
}

/// D [(x/r)¹² − 2(x/r)⁶] times a quintic switch from `start` to `cutoff`:
/// energy (eV) and dE/dr (eV/Å) at squared distance `r2` (Å²).
#[inline]
pub(crate) fn lennard_jones_switched(
    r2: f64,
    distance: f64,
    depth: f64,
    start: f64,
    cutoff: f64,
) -> (f64, f64) {
    let r = r2.sqrt();
    let rho = distance * distance / r2;
    let rho6 = rho * rho * rho;
    let e = depth * (rho6 * rho6 - 2.0 * rho6);
    let de = 12.0 * depth * (rho6 - rho6 * rho6) / r;
    let (s, ds) = switch_down(r, start, cutoff);
    (e * s, de * s + e * ds)
}

/// T_n(c) = cos(nφ) for c = cos φ, and dT_n/dc, for the periodicities UFF uses.
#[inline]
fn chebyshev(n: u8, c: f64) -> (f64, f64) {
    let c2 = c * c;
    match n {
        1 => (c, 1.0),
        2 => (2.0 * c2 - 1.0, 4.0 * c),
        3 => (c * (4.0 * c2 - 3.0), 12.0 * c2 - 3.0),
        6 => {
            let c4 = c2 * c2;
            (
                32.0 * c4 * c2 - 48.0 * c4 + 18.0 * c2 - 1.0,
                c * (192.0 * c4 - 192.0 * c2 + 36.0),
            )
        }
        _ => {
            // General n through the angle; only reached by hand-built topologies.
            let phi = c.clamp(-1.0, 1.0).acos();
            let nf = f64::from(n);
            let sin = phi.sin();
            let derivative = if sin.abs() > 1e-12 {
                nf * (nf * phi).sin() / sin
            } else {
                nf * nf * c.signum().powi(i32::from(n) + 1)
            };
            ((nf * phi).cos(), derivative)
        }
    }
}

impl Potential for Valence {
    fn name(&self) -> &str {
        "valence"
    }

    fn cutoff(&self) -> Option<f64> {
        Some(self.options.cutoff)
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        Ok(self.energy_terms(structure, forces)?.total())
    }
}

/// Per-bond quantities shared by the angle terms: bond vectors r_j − r_i
/// (Å), lengths, periodic image shifts (cells), breaking switches (s, ds/dr) and the
/// gradient dE/d(bond vector) (eV/Å) the terms add to.
struct BondTerms {
    vectors: Vec<[f64; 3]>,
    lengths: Vec<f64>,
    shifts: Vec<[i32; 3]>,
    switches: Vec<(f64, f64)>,
    gradient: Vec<[f64; 3]>,
}

impl BondTerms {
    /// The vector of an arm (its bond's vector, oriented away from the centre).
    fn arm(&self, a: Arm) -> [f64; 3] {
        scale(self.vectors[a.bond], a.sign)
    }

    /// d(s of the arm's bond)/d(arm vector).
    fn switch_gradient(&self, a: Arm) -> [f64; 3] {
        let (_, ds) = self.switches[a.bond];
        scale(self.vectors[a.bond], a.sign * ds / self.lengths[a.bond])
    }

    /// Add dE/d(arm vector) `g` to the arm's bond.
    fn add(&mut self, a: Arm, g: [f64; 3]) {
        add_to(&mut self.gradient[a.bond], scale(g, a.sign));
    }
}

/// The bend terms (eV), switched off with their bonds.
fn bend_terms(bends: &[Bend], bonds: &mut BondTerms) -> f64 {
    let mut energy = 0.0;
    for bend in bends {
        let [au, av] = bend.arms;
        let (su, sv) = (bonds.switches[au.bond].0, bonds.switches[av.bond].0);
        let weight = su * sv;
        if weight == 0.0 {
            continue;
        }
        let (c, dcu, dcv) = cos_angle(bonds.arm(au), bonds.arm(av));
        let (f, slope) = if bend.linear {
            (bend.force_constant * (1.0 + c), bend.force_constant)
        } else {
            let c0 = bend.angle.cos();
            let coefficient = bend.force_constant / (2.0 * bend.angle.sin().powi(2));
            let delta = c - c0;
            (coefficient * delta * delta, 2.0 * coefficient * delta)
        };
        energy += weight * f;
        let mut gu = scale(dcu, weight * slope);
        add_to(&mut gu, scale(bonds.switch_gradient(au), f * sv));
        let mut gv = scale(dcv, weight * slope);
        add_to(&mut gv, scale(bonds.switch_gradient(av), f * su));
        bonds.add(au, gu);
        bonds.add(av, gv);
    }
    energy
}

/// The torsion terms (eV), switched off with their bonds and near-linear angles.
fn torsion_terms(torsions: &[Torsion], linearity: (f64, f64), bonds: &mut BondTerms) -> f64 {
    let (lin_start, lin_end) = linearity;
    let mut energy = 0.0;
    for torsion in torsions {
        let [a1, a2, a3] = torsion.arms;
        let (s1, s2, s3) = (
            bonds.switches[a1.bond].0,
            bonds.switches[a2.bond].0,
            bonds.switches[a3.bond].0,
        );
        let bonds_weight = s1 * s2 * s3;
        if bonds_weight == 0.0 {
            continue;
        }
        let (b1, b2, b3) = (bonds.arm(a1), bonds.arm(a2), bonds.arm(a3));
        let (minus_b1, minus_b2) = (scale(b1, -1.0), scale(b2, -1.0));
        let (g1, dg1_p, dg1_q) = linearity_switch(minus_b1, b2, lin_start, lin_end);
        let (g2, dg2_p, dg2_q) = linearity_switch(minus_b2, b3, lin_start, lin_end);
        let weight = bonds_weight * g1 * g2;
        if weight == 0.0 {
            continue;
        }
        let (c, dc1, dc2, dc3) = cos_dihedral(b1, b2, b3);
        let (t, dt) = chebyshev(torsion.periodicity, c);
        let half = 0.5 * torsion.barrier;
        let f = half * (1.0 - torsion.phase * t);
        let slope = -half * torsion.phase * dt;
        energy += weight * f;
        // d(weight)/d(b1), d(b2), d(b3).
        let g12 = g1 * g2;
        let mut w1 = scale(bonds.switch_gradient(a1), s2 * s3 * g12);
        add_to(&mut w1, scale(dg1_p, -bonds_weight * g2));
        let mut w2 = scale(bonds.switch_gradient(a2), s1 * s3 * g12);
        add_to(&mut w2, scale(dg1_q, bonds_weight * g2));
        add_to(&mut w2, scale(dg2_p, -bonds_weight * g1));
        let mut w3 = scale(bonds.switch_gradient(a3), s1 * s2 * g12);
        add_to(&mut w3, scale(dg2_q, bonds_weight * g1));
        let ws = weight * slope;
        let mut grad1 = scale(dc1, ws);
        add_to(&mut grad1, scale(w1, f));
        let mut grad2 = scale(dc2, ws);
        add_to(&mut grad2, scale(w2, f));
        let mut grad3 = scale(dc3, ws);
        add_to(&mut grad3, scale(w3, f));
        bonds.add(a1, grad1);
        bonds.add(a2, grad2);
        bonds.add(a3, grad3);
    }
    energy
}

/// The inversion (out-of-plane) terms (eV), switched off with their bonds and near-linear angles.
fn inversion_terms(inversions: &[Inversion], linearity: (f64, f64), bonds: &mut BondTerms) -> f64 {
    let (lin_start, lin_end) = linearity;
    let mut energy = 0.0;
    for inversion in inversions {
        let [aa, ab, ac] = inversion.arms;
        let (sa, sb, sc) = (
            bonds.switches[aa.bond].0,
            bonds.switches[ab.bond].0,
            bonds.switches[ac.bond].0,
        );
        let bonds_weight = sa * sb * sc;
        if bonds_weight == 0.0 {
            continue;
        }
        let (va, vb, vc) = (bonds.arm(aa), bonds.arm(ab), bonds.arm(ac));
        let (g, dg_a, dg_b) = linearity_switch(va, vb, lin_start, lin_end);
        let weight = bonds_weight * g;
        if weight == 0.0 {
            continue;
        }
        let (sine, dfa, dfb, dfc) = sin_out_of_plane(va, vb, vc);
        let delta = sine - inversion.reference;
        let f = 0.5 * inversion.force_constant * delta * delta;
        let slope = inversion.force_constant * delta;
        energy += weight * f;
        let ws = weight * slope;
        let mut grad_a = scale(dfa, ws);
        add_to(
            &mut grad_a,
            scale(bonds.switch_gradient(aa), f * sb * sc * g),
        );
        add_to(&mut grad_a, scale(dg_a, f * bonds_weight));
        let mut grad_b = scale(dfb, ws);
        add_to(
            &mut grad_b,
            scale(bonds.switch_gradient(ab), f * sa * sc * g),
        );
        add_to(&mut grad_b, scale(dg_b, f * bonds_weight));
        let mut grad_c = scale(dfc, ws);
        add_to(
            &mut grad_c,
            scale(bonds.switch_gradient(ac), f * sa * sb * g),
        );
        bonds.add(aa, grad_a);
        bonds.add(ab, grad_b);
        bonds.add(ac, grad_c);
    }
    energy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chebyshev_polynomials_are_cosines_of_multiples() {
        for n in [1u8, 2, 3, 6, 4] {
            for phi in [0.3f64, 1.1, 2.0, 2.9] {
                let (t, dt) = chebyshev(n, phi.cos());
                assert!((t - (f64::from(n) * phi).cos()).abs() < 1e-12, "n = {n}");
                let h = 1e-6;
                let numeric =
                    (chebyshev(n, phi.cos() + h).0 - chebyshev(n, phi.cos() - h).0) / (2.0 * h);
                assert!((numeric - dt).abs() < 1e-6, "n = {n}: {numeric} vs {dt}");
            }
        }
    }

    #[test]
    fn switched_lennard_jones_has_its_minimum_at_x() {
        let (e, de) = lennard_jones_switched(3.5 * 3.5, 3.5, 0.01, 10.0, 12.0);
        assert!((e + 0.01).abs() < 1e-15);
        assert!(de.abs() < 1e-15);
        assert_eq!(
            lennard_jones_switched(144.0, 3.5, 0.01, 10.0, 12.0),
            (0.0, 0.0)
        );
    }

    #[test]
    fn options_are_validated() {
        let bad = ValenceOptions {
            break_end: 0.5,
            ..ValenceOptions::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(PotentialError::InvalidParameter { name, .. }) if name == "break_end"
        ));
        let bad = ValenceOptions {
            cutoff: f64::NAN,
            ..ValenceOptions::default()
        };
        assert!(bad.validate().is_err());
        assert!(ValenceOptions::default().validate().is_ok());
    }
}
