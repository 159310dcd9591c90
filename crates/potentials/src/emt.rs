//! Effective-medium theory (EMT) exactly as ASE's `ase.calculators.emt.EMT`
//! computes it (Jacobsen, Stoltze, Nørskov, Surf. Sci. 366, 394 (1996), with
//! ASE's extra H, C, N, O parameters).
//!
//! For atom i with neighbours j (every periodic image within the list cutoff
//! r_list), with the smooth Fermi cutoff w(r) = 1 / (1 + exp(a (r − r_c))):
//!
//! * neighbour density σ₁,ᵢ = Σⱼ χᵢⱼ exp(−η₂,ⱼ (r − β s₀,ⱼ)) w(r), with χᵢⱼ = n₀,ⱼ / n₀,ᵢ;
//! * neutral-sphere radius sᵢ = −ln(σ₁,ᵢ / (12 γ₁,ᵢ)) / (β η₂,ᵢ);
//! * cohesive function E_c,ᵢ = E₀,ᵢ (1 + λᵢ sᵢ) exp(−λᵢ sᵢ);
//! * atomic-sphere correction 6 V₀,ᵢ exp(−κᵢ sᵢ) − ½ Σⱼ (V₀,ᵢ / γ₂,ᵢ) χᵢⱼ exp(−κⱼ (r / β − s₀,ⱼ)) w(r),
//!   the pair sum split symmetrically between i and j as ASE does;
//! * E = Σᵢ (E_c,ᵢ + correction − E₀,ᵢ), so that isolated atoms have energy −E₀
//!   and the fcc crystal at its equilibrium lattice constant has energy ≈ 0.
//!
//! β = 1.809 (ASE keeps this rounded value of (16π/3)^{1/3}/√2). γ₁ and γ₂
//! normalise the sums to 12 for the ideal fcc crystal over its first three
//! shells (12, 6, 24 neighbours at β s₀ √1, √2, √3) weighted by w. The cutoff
//! is global, fixed by the largest s₀ in the whole table (ASE's default
//! `asap_cutoff=False`): r_c is the mean of the 3rd and 4th fcc shell radii
//! of that element, a is chosen so that w = 10⁻⁴ at the 4th shell, and pairs
//! are listed up to r_list = r_c + 0.5 Å (where w ≈ 7·10⁻⁶; beyond it a pair
//! is dropped, as in ASE).

use std::cell::RefCell;

use atoms::Structure;

use atoms::VerletList;

use crate::{Potential, PotentialError, check_buffer};

/// One element's EMT parameters, in the units of the published table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmtParameters {
    /// Chemical symbol.
    pub symbol: &'static str,
    /// Atomic number Z.
    pub number: u8,
    /// Cohesive energy E₀ in eV (negative).
    pub e0: f64,
    /// Neutral-sphere radius s₀ in bohr.
    pub s0: f64,
    /// Pair-potential strength V₀ in eV.
    pub v0: f64,
    /// Density decay η₂ in 1/bohr.
    pub eta2: f64,
    /// Pair-potential decay κ in 1/bohr.
    pub kappa: f64,
    /// Cohesive-function decay λ in 1/bohr.
    pub lambda: f64,
    /// Reference electron density n₀ in 1/bohr³.
    pub n0: f64,
}

const fn row(
    symbol: &'static str,
    number: u8,
    [e0, s0, v0, eta2, kappa, lambda, n0]: [f64; 7],
) -> EmtParameters {
    EmtParameters {
        symbol,
        number,
        e0,
        s0,
        v0,
        eta2,
        kappa,
        lambda,
        n0,
    }
}

/// ASE's EMT parameter table (`ase.calculators.emt.parameters`): the metals
/// Al, Cu, Ag, Au, Ni, Pd, Pt of Jacobsen, Stoltze and Nørskov (1996) and
/// ASE's H, C, N, O, which ASE itself marks as "not for any serious use".
/// Columns: E₀ (eV), s₀ (bohr), V₀ (eV), η₂, κ, λ (1/bohr), n₀ (1/bohr³);
/// identical to `tests/data/emt_parameters.json`, which a test compares.
pub const EMT_PARAMETERS: [EmtParameters; 11] = [
    row("Al", 13, [-3.28, 3.00, 1.493, 1.240, 2.000, 1.169, 0.00700]),
    row("Cu", 29, [-3.51, 2.67, 2.476, 1.652, 2.740, 1.906, 0.00910]),
    row("Ag", 47, [-2.96, 3.01, 2.132, 1.652, 2.790, 1.892, 0.00547]),
    row("Au", 79, [-3.80, 3.00, 2.321, 1.674, 2.873, 2.182, 0.00703]),
    row("Ni", 28, [-4.44, 2.60, 3.673, 1.669, 2.757, 1.948, 0.01030]),
    row("Pd", 46, [-3.90, 2.87, 2.773, 1.818, 3.107, 2.155, 0.00688]),
    row("Pt", 78, [-5.85, 2.90, 4.067, 1.812, 3.145, 2.192, 0.00802]),
    row("H", 1, [-3.21, 1.31, 0.132, 2.652, 2.790, 3.892, 0.00547]),
    row("C", 6, [-3.50, 1.81, 0.332, 1.652, 2.790, 1.892, 0.01322]),
    row("N", 7, [-5.10, 1.88, 0.132, 1.652, 2.790, 1.892, 0.01222]),
    row("O", 8, [-4.60, 1.95, 0.332, 1.652, 2.790, 1.892, 0.00850]),
];

/// The EMT parameters of atomic number `number`, if the table has them.
pub fn emt_parameters(number: u8) -> Option<&'static EmtParameters> {
    EMT_PARAMETERS.iter().find(|p| p.number == number)
}

/// The bohr radius in Å, as `ase.units.Bohr` (CODATA 2014).
pub const BOHR: f64 = 0.5291772105638411;

/// β = (16π/3)^{1/3} / √2, with ASE's historical rounding.
pub const BETA: f64 = 1.809;

const ELEMENTS: usize = EMT_PARAMETERS.len();

/// Per-element constants in Å and eV, derived once from the table.
#[derive(Clone, Copy, Debug, Default)]
struct Species {
    e0: f64,
    v0: f64,
    eta2: f64,
    kappa: f64,
    lambda: f64,
    /// β s₀ in Å, the nearest-neighbour distance of the ideal crystal.
    beta_s0: f64,
    /// 1 / (12 γ₁).
    inverse_12_gamma1: f64,
    /// −½ V₀ / γ₂ in eV.
    pair_prefactor: f64,
}

/// Constants of one ordered element pair (s = the atom, o = its neighbour).
#[derive(Clone, Copy, Debug, Default)]
struct PairConstants {
    /// χ_so exp(η₂,o β s₀,o): σ₁ contribution of o to s is this × exp(−η₂,o r) w.
    density: f64,
    /// −½ V₀,s/γ₂,s χ_so exp(κ_o s₀,o): the pair energy "es" is this × exp(−κ_o r/β) w.
    pair: f64,
}

/// Reusable per-call storage, so that repeated calls do not allocate.
///
/// One per thread, as the pair potentials keep theirs: the model stays a
/// plain value without a lock in the hot path, and sharing is safe because
/// the Verlet list rebuilds whenever the structure, cell or cutoff differ
/// from those it was built for.
#[derive(Default)]
struct Workspace {
    neighbours: VerletList,
    sigma1: Vec<f64>,
    deds: Vec<f64>,
    pairs: Vec<PairTerm>,
}

/// What the second (force) pass needs of each listed pair.
#[derive(Clone, Copy)]
struct PairTerm {
    i: u32,
    j: u32,
    vector: [f64; 3],
    inverse_r: f64,
    /// dσ₁,ᵢ/dr from atom j.
    dsigma1_i: f64,
    /// dσ₁,ⱼ/dr from atom i.
    dsigma1_j: f64,
}

/// Effective-medium theory as ASE's `EMT()` calculator computes it (energy in
/// eV, forces in eV/Å), for any mix of Al, Cu, Ag, Au, Ni, Pd, Pt, H, C, N, O,
/// periodic or not. See the module documentation for the formulas.
pub struct Emt {
    species: [Species; ELEMENTS],
    pairs: [[PairConstants; ELEMENTS]; ELEMENTS],
    /// Midpoint r_c of the Fermi cutoff (Å).
    rc: f64,
    /// Neighbour-list cutoff r_c + 0.5 Å.
    rc_list: f64,
    /// Steepness a of the Fermi cutoff (1/Å).
    acut: f64,
    /// Element index per atomic number (usize::MAX: no parameters).
    index_of: [usize; 256],
}

thread_local! {
    static WORKSPACE: RefCell<Workspace> = RefCell::new(Workspace::default());
}

impl std::fmt::Debug for Emt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emt")
            .field("rc", &self.rc)
            .field("rc_list", &self.rc_list)
            .field("acut", &self.acut)
            .finish_non_exhaustive()
    }
}

impl Default for Emt {
    fn default() -> Self {
        Self::new()
    }
}

impl Clone for Emt {
    fn clone(&self) -> Self {
        Self::new()
    }
}

impl Emt {
    /// EMT with ASE's parameters and cutoff.
    pub fn new() -> Self {
        let max_s0 = EMT_PARAMETERS
            .iter()
            .map(|p| p.s0)
            .fold(f64::NEG_INFINITY, f64::max)
            * BOHR;
        let r1nn = BETA * max_s0;
        let rc = r1nn * 0.5 * (3f64.sqrt() + 2.0);
        let r4nn = 2.0 * r1nn;
        let acut = (1.0f64 / 1e-4 - 1.0).ln() / (r4nn - rc);
        let rc_list = rc + 0.5;
        let fermi = |r: f64| 1.0 / (1.0 + (acut * (r - rc)).exp());

        let mut species = [Species::default(); ELEMENTS];
        for (s, p) in species.iter_mut().zip(&EMT_PARAMETERS) {
            let s0 = p.s0 * BOHR;
            let eta2 = p.eta2 / BOHR;
            let kappa = p.kappa / BOHR;
            // γ₁, γ₂: the fcc sums over shells of 12, 6, 24 neighbours.
            let mut gamma1 = 0.0;
            let mut gamma2 = 0.0;
            for (count, shell) in [(12.0, 1.0f64), (6.0, 2.0), (24.0, 3.0)] {
                let r = BETA * s0 * shell.sqrt();
                let x = count * fermi(r) / 12.0;
                gamma1 += x * (-eta2 * (r - BETA * s0)).exp();
                gamma2 += x * (-kappa / BETA * (r - BETA * s0)).exp();
            }
            *s = Species {
                e0: p.e0,
                v0: p.v0,
                eta2,
                kappa,
                lambda: p.lambda / BOHR,
                beta_s0: BETA * s0,
                inverse_12_gamma1: 1.0 / (12.0 * gamma1),
                pair_prefactor: -0.5 * p.v0 / gamma2,
            };
        }
        let mut pairs = [[PairConstants::default(); ELEMENTS]; ELEMENTS];
        for s in 0..ELEMENTS {
            for o in 0..ELEMENTS {
                let chi = EMT_PARAMETERS[o].n0 / EMT_PARAMETERS[s].n0;
                let so = &species[o];
                pairs[s][o] = PairConstants {
                    density: chi * (so.eta2 * so.beta_s0).exp(),
                    pair: species[s].pair_prefactor * chi * (so.kappa * so.beta_s0 / BETA).exp(),
                };
            }
        }
        let mut index_of = [usize::MAX; 256];
        for (k, p) in EMT_PARAMETERS.iter().enumerate() {
            index_of[usize::from(p.number)] = k;
        }
        Self {
            species,
            pairs,
            rc,
            rc_list,
            acut,
            index_of,
        }
    }

    /// Midpoint of the smooth Fermi cutoff r_c in Å (≈ 5.377).
    pub fn fermi_cutoff(&self) -> f64 {
        self.rc
    }

    /// Check that every element of `structure` has EMT parameters.
    pub fn check_elements(&self, structure: &Structure) -> Result<(), PotentialError> {
        for (index, &z) in structure.numbers.iter().enumerate() {
            if self.index_of[usize::from(z)] == usize::MAX {
                let symbol = atoms::elements::by_number(z)
                    .map_or_else(|| format!("Z={z}"), |e| e.symbol.to_string());
                return Err(PotentialError::UnknownElement {
                    model: "emt".into(),
                    symbol,
                    index,
                });
            }
        }
        Ok(())
    }

    fn compute(
        &self,
        structure: &Structure,
        mut forces: Option<&mut [[f64; 3]]>,
        work: &mut Workspace,
    ) -> Result<f64, PotentialError> {
        let n = structure.len();
        if structure.positions.len() != n {
            return Err(PotentialError::Unsupported {
                model: "emt".into(),
                reason: format!("{} positions for {n} atoms", structure.positions.len()),
            });
        }
        if let Some(forces) = forces.as_deref_mut() {
            check_buffer(structure, forces)?;
            forces.fill([0.0; 3]);
        }
        self.check_elements(structure)?;
        let listed = work
            .neighbours
            .update(structure, self.rc_list)
            .map_err(|error| PotentialError::Unsupported {
                model: "emt".into(),
                reason: error.to_string(),
            })?;
        let positions = &structure.positions;
        let kind: &[u8] = &structure.numbers;
        let element = |atom: usize| self.index_of[usize::from(kind[atom])];

        work.sigma1.clear();
        work.sigma1.resize(n, 0.0);
        work.pairs.clear();
        let want_forces = forces.is_some();
        let rc_list2 = self.rc_list * self.rc_list;
        let mut energy = 0.0;

        // Pass 1: densities σ₁, the pair part of the correction and its forces.
        for pair in listed {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let (pi, pj, t) = (positions[i], positions[j], pair.shift);
            let d = [
                pj[0] + t[0] - pi[0],
                pj[1] + t[1] - pi[1],
                pj[2] + t[2] - pi[2],
            ];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if r2 >= rc_list2 {
                continue;
            }
            let r = r2.sqrt();
            let (s, o) = (element(i), element(j));
            let (ps, po) = (&self.species[s], &self.species[o]);
            let w = 1.0 / (1.0 + (self.acut * (r - self.rc)).exp());
            // (dw/dr) / w
            let dw_over_w = self.acut * (w - 1.0);
            let to_s = &self.pairs[s][o];
            let to_o = &self.pairs[o][s];
            let exp_eta_o = (-po.eta2 * r).exp();
            let exp_kappa_o = (-po.kappa / BETA * r).exp();
            let (exp_eta_s, exp_kappa_s) = if s == o {
                (exp_eta_o, exp_kappa_o)
            } else {
                ((-ps.eta2 * r).exp(), (-ps.kappa / BETA * r).exp())
            };
            let sigma_to_i = to_s.density * exp_eta_o * w;
            let sigma_to_j = to_o.density * exp_eta_s * w;
            work.sigma1[i] += sigma_to_i;
            work.sigma1[j] += sigma_to_j;
            // ASE's es (atom i's prefactor) and eo (atom j's); the pair's energy is es + eo.
            let es = to_s.pair * exp_kappa_o * w;
            let eo = to_o.pair * exp_kappa_s * w;
            energy += es + eo;
            if want_forces {
                let de_dr = es * (dw_over_w - po.kappa / BETA) + eo * (dw_over_w - ps.kappa / BETA);
                let inverse_r = 1.0 / r;
                if let Some(forces) = forces.as_deref_mut() {
                    let g = de_dr * inverse_r;
                    for k in 0..3 {
                        forces[i][k] += g * d[k];
                        forces[j][k] -= g * d[k];
                    }
                }
                work.pairs.push(PairTerm {
                    i: i as u32,
                    j: j as u32,
                    vector: d,
                    inverse_r,
                    dsigma1_i: sigma_to_i * (dw_over_w - po.eta2),
                    dsigma1_j: sigma_to_j * (dw_over_w - ps.eta2),
                });
            }
        }

        // Per atom: the cohesive function and 6 V₀ exp(−κ s), and dE/dσ₁.
        work.deds.clear();
        work.deds.resize(n, 0.0);
        for atom in 0..n {
            let p = &self.species[element(atom)];
            energy -= p.e0;
            let sigma1 = work.sigma1[atom];
            if sigma1 <= 0.0 {
                // No neighbours: ASE leaves the atom at −E₀.
                continue;
            }
            let ds = -(sigma1 * p.inverse_12_gamma1).ln() / (BETA * p.eta2);
            let lambda_ds = p.lambda * ds;
            let exp_lambda = (-lambda_ds).exp();
            let six_v0_exp = 6.0 * p.v0 * (-p.kappa * ds).exp();
            energy += p.e0 * (1.0 + lambda_ds) * exp_lambda + six_v0_exp;
            let de_ds = -p.e0 * p.lambda * lambda_ds * exp_lambda - p.kappa * six_v0_exp;
            // ds/dσ₁ = −1 / (β η₂ σ₁)
            work.deds[atom] = de_ds / (-BETA * p.eta2 * sigma1);
        }

        // Pass 2: forces from the densities.
        if let Some(forces) = forces.as_deref_mut() {
            for term in &work.pairs {
                let (i, j) = (term.i as usize, term.j as usize);
                let de_dr = work.deds[i] * term.dsigma1_i + work.deds[j] * term.dsigma1_j;
                let g = de_dr * term.inverse_r;
                let d = term.vector;
                for k in 0..3 {
                    forces[i][k] += g * d[k];
                    forces[j][k] -= g * d[k];
                }
            }
        }

        let finite_forces = forces
            .as_deref()
            .is_none_or(|f| f.iter().all(|v| v.iter().all(|x| x.is_finite())));
        if !energy.is_finite() || !finite_forces {
            return Err(PotentialError::NonFinite {
                model: "emt".into(),
            });
        }
        Ok(energy)
    }
}

impl Potential for Emt {
    fn name(&self) -> &str {
        "emt"
    }

    fn cutoff(&self) -> Option<f64> {
        Some(self.rc_list)
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        WORKSPACE.with(|work| self.compute(structure, Some(forces), &mut work.borrow_mut()))
    }

    fn energy(&self, structure: &Structure) -> Result<f64, PotentialError> {
        WORKSPACE.with(|work| self.compute(structure, None, &mut work.borrow_mut()))
    }
}
