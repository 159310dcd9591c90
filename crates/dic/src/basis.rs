//! The delocalized internal coordinates of one set of atoms: U, B̃ = Uᵀ B and
//! d = Uᵀ (q − q₀).

use atoms::{Cell, Structure};
use faer::{Mat, MatRef, Side};
use internals::{Geometry, Kind, PrimitiveSet};

use crate::error::DicError;
use crate::frame::{principal_axis, rigid_modes, whole_offsets};
use crate::options::DicOptions;

/// Delocalized internal coordinates (Baker 1996) over a set of atoms.
///
/// Columns of U are orthonormal vectors in the space of the M primitives;
/// coordinate k is d_k = Σ_r U_rk (q_r − q₀_r), with q₀ the primitive values
/// of the geometry the basis was built from and torsion differences wrapped
/// into (−π, π]. Primitives listed in [`DicBasis::held`] are constraints:
/// U is orthogonal to their projections and the back-transformation keeps
/// their values.
#[derive(Clone, Debug, PartialEq)]
pub struct DicBasis {
    atoms: Vec<usize>,
    local: Vec<usize>,
    offsets: Vec<[f64; 3]>,
    cell: Option<Cell>,
    primitives: PrimitiveSet,
    reference: Vec<f64>,
    /// Uᵀ (K × M): column r holds primitive r's coefficients in every DIC.
    coefficients: Mat<f64>,
    eigenvalues: Vec<f64>,
    threshold: f64,
    relative_threshold: f64,
    held: Vec<usize>,
    linear: bool,
}

/// The most atoms of one DIC block. Its eigenproblem is dense, 3n × 3n,
/// so time grows as n³ and memory as n²: 2000 atoms take minutes and about
/// 1.6 GB (BENCHMARKS.md, hostile structures); a larger block is an error
/// ([`DicError::TooLarge`]) rather than a run that never ends or exhausts
/// memory.
pub const MAX_BLOCK_ATOMS: usize = 2000;

/// Marks atoms outside a block in the global → local index map.
pub(crate) const OUTSIDE: usize = usize::MAX;

impl DicBasis {
    /// Build the primitives of `atoms` (global indices) in `structure` and
    /// their DICs.
    ///
    /// Fragments inside `atoms` are joined by auxiliary bonds, so the DICs of
    /// any set of n atoms number 3n − 6 (3n − 5 when linear, none for a
    /// single atom) unless the primitives are genuinely incomplete.
    pub fn build(
        structure: &Structure,
        atoms: &[usize],
        options: &DicOptions,
    ) -> Result<Self, DicError> {
        options.validate()?;
        let atoms = checked_atoms(structure, atoms)?;
        too_large(atoms.len())?;
        let mut internals = options.internals.clone();
        internals.atoms = Some(atoms.clone());
        internals.join_fragments = true;
        let primitives = PrimitiveSet::build(structure, &internals)?;
        Self::from_primitives(structure, primitives, &atoms, options)
    }

    /// DICs of an already built primitive set (e.g. one with added
    /// constraint primitives) over `atoms`.
    ///
    /// The eigenvectors come from the 3n × 3n matrix Bᵀ B with the rigid-body
    /// modes projected out; U = B V Λ^(−1/2) are then the left singular
    /// vectors of B, i.e. the eigenvectors of G = B Bᵀ with the same non-zero
    /// eigenvalues. 3n is at most M (every atom has at least one primitive),
    /// usually a third of it, so this is the smallest dense eigenproblem
    /// that gives them.
    pub fn from_primitives(
        structure: &Structure,
        primitives: PrimitiveSet,
        atoms: &[usize],
        options: &DicOptions,
    ) -> Result<Self, DicError> {
        options.validate()?;
        let atoms = checked_atoms(structure, atoms)?;
        if primitives.n_atoms() != structure.len() {
            return Err(DicError::Length {
                what: "primitive set atoms",
                expected: structure.len(),
                found: primitives.n_atoms(),
            });
        }
        let n = atoms.len();
        too_large(n)?;
        let mut local = vec![OUTSIDE; structure.len()];
        for (l, &a) in atoms.iter().enumerate() {
            local[a] = l;
        }
        for p in primitives.primitives() {
            if let Some(&outside) = p.atoms().iter().find(|&&a| local[a] == OUTSIDE) {
                return Err(DicError::AtomIndex {
                    index: outside,
                    n_atoms: structure.len(),
                });
            }
        }
        let offsets = whole_offsets(structure, primitives.connectivity(), &atoms)?;
        let whole: Vec<[f64; 3]> = atoms
            .iter()
            .zip(&offsets)
            .map(|(&a, o)| {
                let p = structure.positions[a];
                [p[0] + o[0], p[1] + o[1], p[2] + o[2]]
            })
            .collect();
        let linear = is_linear(&primitives, n);
        let masses: Vec<f64> = atoms.iter().map(|&a| structure.element(a).mass).collect();
        let axis = if linear && n > 1 {
            Some(principal_axis(&whole, &masses)?)
        } else {
            None
        };

        let geometry = Geometry::of(structure);
        let b = primitives.b_sparse_at(&geometry)?;
        let reference = primitives.values_at(&geometry)?;
        let m = primitives.len();

        // G = Bᵀ B over the block's columns, accumulated from the sparse rows.
        let dim = 3 * n;
        let mut g = Mat::<f64>::zeros(dim, dim);
        for r in 0..m {
            let row: Vec<(usize, [f64; 3])> = b.row(r).map(|(a, v)| (local[a], v)).collect();
            for &(la, ga) in &row {
                for &(lb, gb) in &row {
                    for i in 0..3 {
                        for j in 0..3 {
                            g[(3 * la + i, 3 * lb + j)] += ga[i] * gb[j];
                        }
                    }
                }
            }
        }
        // Project the rigid-body modes out: Q G Q with Q = I − R Rᵀ. For
        // rotation-invariant primitives G R = 0 already; lab-fixed linear
        // bends are not invariant, and this keeps their DICs internal.
        let rigid = rigid_modes(&whole, axis);
        let gr = &g * &rigid;
        let rgr = rigid.transpose() * &gr;
        let g = &g - &gr * rigid.transpose() - &rigid * gr.transpose()
            + &rigid * (&rgr * rigid.transpose());

        let (eigenvalues, vectors) = if dim == 0 || m == 0 {
            (Vec::new(), Mat::<f64>::zeros(dim, 0))
        } else {
            let evd = g
                .self_adjoint_eigen(Side::Lower)
                .map_err(|_| DicError::Decomposition {
                    what: "eigendecomposition",
                    size: dim,
                })?;
            let s = evd.S().column_vector();
            let values: Vec<f64> = (0..dim).map(|i| s[i]).collect();
            (values, evd.U().to_owned())
        };
        let largest = eigenvalues.last().copied().unwrap_or(0.0).max(0.0);
        let threshold = options.eigenvalue_threshold * largest;
        // Descending order: DIC 0 is the stiffest combination.
        let kept: Vec<usize> = (0..eigenvalues.len())
            .rev()
            .filter(|&i| largest > 0.0 && eigenvalues[i] > threshold)
            .collect();
        let k = kept.len();
        // Vᵀ scaled by Λ^(−1/2), K × 3n, so that column c holds every DIC's
        // coefficient of Cartesian column c.
        let mut scaled = Mat::<f64>::zeros(k, dim);
        for (j, &e) in kept.iter().enumerate() {
            let inverse_root = 1.0 / eigenvalues[e].sqrt();
            let column = vectors.col_as_slice(e);
            for (c, &v) in column.iter().enumerate() {
                scaled[(j, c)] = v * inverse_root;
            }
        }
        let mut coefficients = Mat::<f64>::zeros(k, m);
        for r in 0..m {
            let column = coefficients.col_as_slice_mut(r);
            for (atom, v) in b.row(r) {
                let la = local[atom];
                for c in 0..3 {
                    let source = scaled.col_as_slice(3 * la + c);
                    for (x, s) in column.iter_mut().zip(source) {
                        *x += v[c] * s;
                    }
                }
            }
        }
        Ok(Self {
            atoms,
            local,
            offsets,
            cell: structure.cell,
            primitives,
            reference,
            coefficients,
            eigenvalues: kept.iter().map(|&i| eigenvalues[i]).collect(),
            threshold,
            relative_threshold: options.eigenvalue_threshold,
            held: Vec::new(),
            linear,
        })
    }

    /// This basis with other vectors U′ (M × K′, orthonormal columns) and
    /// primitives held at their values: the result of projecting constraints out.
    ///
    /// The "eigenvalue" of each new vector is its Rayleigh quotient
    /// ‖Bᵀu‖² at the reference geometry (equal to λ for an eigenvector of G).
    pub fn with_vectors(
        &self,
        structure: &Structure,
        vectors: MatRef<'_, f64>,
        held: Vec<usize>,
    ) -> Result<Self, DicError> {
        let m = self.primitives.len();
        let invalid = |reason: String| DicError::InvalidBasis { rows: m, reason };
        if vectors.nrows() != m {
            return Err(invalid(format!("got {} rows", vectors.nrows())));
        }
        if let Some(&bad) = held.iter().find(|&&r| r >= m) {
            return Err(invalid(format!("held primitive {bad} is not in the set")));
        }
        let overlap = vectors.transpose() * vectors;
        for i in 0..vectors.ncols() {
            for j in 0..vectors.ncols() {
                let expected = if i == j { 1.0 } else { 0.0 };
                if (overlap[(i, j)] - expected).abs() > 1e-8 {
                    return Err(invalid(format!(
                        "columns {i} and {j} have overlap {:.3e}",
                        overlap[(i, j)]
                    )));
                }
            }
        }
        let geometry = self.geometry(&structure.positions);
        let b = self.primitives.b_sparse_at(&geometry)?;
        let k = vectors.ncols();
        let mut eigenvalues = Vec::with_capacity(k);
        for j in 0..k {
            let u: Vec<f64> = (0..m).map(|r| vectors[(r, j)]).collect();
            let bt_u = b.transpose_mul(&u)?;
            eigenvalues.push(bt_u.iter().map(|x| x * x).sum());
        }
        let mut basis = self.clone();
        basis.coefficients = vectors.transpose().to_owned();
        basis.eigenvalues = eigenvalues;
        basis.held = held;
        Ok(basis)
    }

    /// Number of DICs, K.
    pub fn len(&self) -> usize {
        self.coefficients.nrows()
    }

    /// `true` when there is no DIC (a single atom, or no primitive).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The atoms (global indices, ascending) the coordinates act on.
    pub fn atoms(&self) -> &[usize] {
        &self.atoms
    }

    /// The primitive internal coordinates, rows of B.
    pub fn primitives(&self) -> &PrimitiveSet {
        &self.primitives
    }

    /// Primitive values q₀ (Å, rad) of the geometry the basis was built from.
    pub fn reference_values(&self) -> &[f64] {
        &self.reference
    }

    /// U (M × K): column k holds DIC k's coefficients on the primitives.
    pub fn vectors(&self) -> MatRef<'_, f64> {
        self.coefficients.transpose()
    }

    /// Eigenvalue of G for each DIC, largest first (Å² per Å² for stretches,
    /// rad² per Å² for angles: the stiffness of the combination in B).
    pub fn eigenvalues(&self) -> &[f64] {
        &self.eigenvalues
    }

    /// The absolute eigenvalue threshold used: relative threshold × λ_max.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// The relative eigenvalue threshold the basis was built with.
    pub fn relative_threshold(&self) -> f64 {
        self.relative_threshold
    }

    /// Primitive rows held at their values (constraints).
    pub fn held(&self) -> &[usize] {
        &self.held
    }

    /// `true` when the atoms are treated as linear (all their angles are
    /// linear bends, or two atoms): 3n − 5 DICs and two rotations.
    pub fn is_linear(&self) -> bool {
        self.linear
    }

    /// Lattice offsets (Å) that make the atoms whole, in the order of [`DicBasis::atoms`].
    pub fn offsets(&self) -> &[[f64; 3]] {
        &self.offsets
    }

    /// Geometry view of full-structure positions with this basis's cell.
    pub(crate) fn geometry<'a>(&self, positions: &'a [[f64; 3]]) -> Geometry<'a> {
        Geometry::new(positions, self.cell.as_ref())
    }

    /// Global → local atom index (OUTSIDE for atoms not in the basis).
    pub(crate) fn local(&self) -> &[usize] {
        &self.local
    }

    /// Uᵀ as stored: K × M, column r contiguous.
    pub(crate) fn coefficients(&self) -> &Mat<f64> {
        &self.coefficients
    }

    /// d = Uᵀ Δq for primitive differences `dq` (M).
    pub fn project(&self, dq: &[f64]) -> Result<Vec<f64>, DicError> {
        if dq.len() != self.primitives.len() {
            return Err(DicError::Length {
                what: "primitive differences",
                expected: self.primitives.len(),
                found: dq.len(),
            });
        }
        let mut d = vec![0.0; self.len()];
        for (r, &x) in dq.iter().enumerate() {
            if x != 0.0 {
                for (di, u) in d.iter_mut().zip(self.coefficients.col_as_slice(r)) {
                    *di += u * x;
                }
            }
        }
        Ok(d)
    }

    /// DIC values d = Uᵀ (q − q₀) of a structure of the same atoms (Å, rad).
    pub fn values(&self, structure: &Structure) -> Result<Vec<f64>, DicError> {
        let q = self
            .primitives
            .values_at(&self.geometry(&structure.positions))?;
        let dq = self.primitives.difference(&q, &self.reference)?;
        self.project(&dq)
    }

    /// Number of primitives of `kind` in the set.
    pub fn count_of(&self, kind: Kind) -> usize {
        self.primitives.indices_of(kind).len()
    }
}

/// Linear: two atoms, or several whose every angle is a linear bend.
fn is_linear(primitives: &PrimitiveSet, n: usize) -> bool {
    if n < 2 {
        return false;
    }
    if n == 2 {
        return true;
    }
    let kinds: Vec<Kind> = primitives.primitives().iter().map(|p| p.kind()).collect();
    kinds.contains(&Kind::LinearBend)
        && !kinds
            .iter()
            .any(|k| matches!(k, Kind::Bend | Kind::Torsion | Kind::OutOfPlane))
}

/// [`DicError::TooLarge`] for a block of more than [`MAX_BLOCK_ATOMS`] atoms.
fn too_large(atoms: usize) -> Result<(), DicError> {
    if atoms > MAX_BLOCK_ATOMS {
        return Err(DicError::TooLarge {
            atoms,
            limit: MAX_BLOCK_ATOMS,
        });
    }
    Ok(())
}

fn checked_atoms(structure: &Structure, atoms: &[usize]) -> Result<Vec<usize>, DicError> {
    structure.validate()?;
    if let Some(&index) = atoms.iter().find(|&&a| a >= structure.len()) {
        return Err(DicError::AtomIndex {
            index,
            n_atoms: structure.len(),
        });
    }
    let mut atoms = atoms.to_vec();
    atoms.sort_unstable();
    atoms.dedup();
    Ok(atoms)
}
