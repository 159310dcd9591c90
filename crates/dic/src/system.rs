//! A complete curvilinear coordinate system: blocks of DICs, subsystems
//! (translations, rotations and DICs) and Cartesian atoms, with the
//! generalized inverse of B̃ and the iterative back-transformation.

use atoms::Structure;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::solvers::Llt;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};
use internals::{Connectivity, Kind, Options as InternalsOptions};

use crate::basis::DicBasis;
use crate::error::DicError;
use crate::options::{BackTransformOptions, DicOptions};
use crate::rigid::RigidBody;

/// What a block of coordinates is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockKind {
    /// DICs of a set of atoms without rigid motions (`--coords dic`).
    Internal,
    /// A subsystem of a CDIC set: translations, rotations and its DICs.
    Subsystem,
    /// Atoms in no subsystem: their Cartesian x, y, z.
    Cartesian,
}

/// One coordinate of a [`CoordinateSystem`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Coordinate {
    /// Centre-of-mass displacement of a subsystem along x, y or z (Å).
    Translation {
        /// Block index.
        block: usize,
        /// 0, 1, 2 for x, y, z.
        axis: usize,
    },
    /// Rotation of a subsystem (rad): yaw, pitch, roll (0, 1, 2), or the two
    /// tilts of a linear subsystem (0, 1).
    Rotation {
        /// Block index.
        block: usize,
        /// Which angle.
        axis: usize,
    },
    /// Delocalized internal coordinate `index` of a block (mixed Å and rad).
    Internal {
        /// Block index.
        block: usize,
        /// DIC index within the block, stiffest first.
        index: usize,
    },
    /// Cartesian component of an atom in no subsystem (Å).
    Cartesian {
        /// Block index.
        block: usize,
        /// Global atom index.
        atom: usize,
        /// 0, 1, 2 for x, y, z.
        axis: usize,
    },
}

/// A set of atoms and its coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    kind: BlockKind,
    atoms: Vec<usize>,
    offsets: Vec<[f64; 3]>,
    dic: Option<DicBasis>,
    rigid: Option<RigidBody>,
    reference: Vec<[f64; 3]>,
}

impl Block {
    /// What the block is.
    pub fn kind(&self) -> BlockKind {
        self.kind
    }

    /// Its atoms (global indices, ascending).
    pub fn atoms(&self) -> &[usize] {
        &self.atoms
    }

    /// Its DICs, if any.
    pub fn dic(&self) -> Option<&DicBasis> {
        self.dic.as_ref()
    }

    /// Its rigid-body coordinates, for subsystems.
    pub fn rigid(&self) -> Option<&RigidBody> {
        self.rigid.as_ref()
    }

    /// Number of translations.
    pub fn n_translations(&self) -> usize {
        if self.rigid.is_some() { 3 } else { 0 }
    }

    /// Number of rotations.
    pub fn n_rotations(&self) -> usize {
        self.rigid.as_ref().map_or(0, RigidBody::n_rotations)
    }

    /// Number of DICs.
    pub fn n_internal(&self) -> usize {
        self.dic.as_ref().map_or(0, DicBasis::len)
    }

    /// Number of Cartesian coordinates.
    pub fn n_cartesian(&self) -> usize {
        if self.kind == BlockKind::Cartesian {
            3 * self.atoms.len()
        } else {
            0
        }
    }

    /// Number of primitives held at their values (constraints).
    pub fn n_held(&self) -> usize {
        self.dic.as_ref().map_or(0, |d| d.held().len())
    }

    /// Number of coordinates of the block.
    pub fn len(&self) -> usize {
        self.n_translations() + self.n_rotations() + self.n_internal() + self.n_cartesian()
    }

    /// `true` when the block has no coordinate.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn whole(&self, positions: &[[f64; 3]]) -> Vec<[f64; 3]> {
        self.atoms
            .iter()
            .zip(&self.offsets)
            .map(|(&a, o)| {
                let p = positions[a];
                [p[0] + o[0], p[1] + o[1], p[2] + o[2]]
            })
            .collect()
    }

    /// Values of the block's coordinates and the continuous primitive
    /// differences from the reference, following `previous` so that torsions
    /// passing ±π keep counting instead of jumping by 2π.
    fn evaluate(
        &self,
        positions: &[[f64; 3]],
        previous: Option<&Tracked>,
    ) -> Result<Tracked, DicError> {
        let mut values = Vec::with_capacity(self.len());
        if let Some(rigid) = &self.rigid {
            values.extend(rigid.values(&self.whole(positions))?);
        }
        let mut q = Vec::new();
        let mut dq = Vec::new();
        if let Some(dic) = &self.dic {
            let set = dic.primitives();
            q = set.values_at(&dic.geometry(positions))?;
            dq = match previous {
                Some(p) => {
                    let step = set.difference(&q, &p.q)?;
                    step.iter().zip(&p.dq).map(|(s, d)| d + s).collect()
                }
                None => set.difference(&q, dic.reference_values())?,
            };
            values.extend(dic.project(&dq)?);
        }
        if self.kind == BlockKind::Cartesian {
            for (&a, r) in self.atoms.iter().zip(&self.reference) {
                for k in 0..3 {
                    values.push(positions[a][k] - r[k]);
                }
            }
        }
        Ok(Tracked { values, q, dq })
    }

    /// Why the coordinates cannot be followed further at `positions`: the
    /// primitive closest to the edge of its range (a bond shrunk to almost
    /// nothing, a bend near 0 or π where it and the torsions through it lose
    /// their derivatives, a linear bend turned past 90°, an out-of-plane
    /// angle near ±90°), or else a fold of the map x → d, where
    /// B̃ = Uᵀ B(x) turns singular because the range of B(x) has rotated away
    /// from the fixed basis U (`amplification`: the last Newton correction
    /// over its residual).
    fn wall(&self, positions: &[[f64; 3]], amplification: f64) -> String {
        let fold = || {
            format!(
                "the coordinate map folds: B̃ is nearly singular or strongly curved there \
                 (the last Newton correction was {amplification:.1e} times its residual)"
            )
        };
        let Some(dic) = self.dic.as_ref() else {
            return fold();
        };
        let set = dic.primitives();
        let Ok(q) = set.values_at(&dic.geometry(positions)) else {
            return fold();
        };
        use std::f64::consts::{FRAC_PI_2, PI};
        // (severity in [0, 1], description) of every primitive past its soft edge.
        let mut worst: Option<(f64, String)> = None;
        for (p, &v) in set.primitives().iter().zip(&q) {
            let a = p.atoms();
            let joined = a.iter().map(usize::to_string).collect::<Vec<_>>().join("-");
            let candidate = match p.kind() {
                Kind::Stretch if v < WALL_BOND => Some((
                    1.0 - v / WALL_BOND,
                    format!("the bond {joined} has shrunk to {v:.3} Å"),
                )),
                Kind::Bend if v.min(PI - v) < WALL_ANGLE => Some((
                    1.0 - v.min(PI - v) / WALL_ANGLE,
                    format!("the angle {joined} has reached {:.1}°", v.to_degrees()),
                )),
                Kind::LinearBend if v.abs() > FRAC_PI_2 => Some((
                    (v.abs() - FRAC_PI_2) / FRAC_PI_2,
                    format!(
                        "the linear bend {joined} has turned by {:.1}°",
                        v.abs().to_degrees()
                    ),
                )),
                Kind::OutOfPlane if FRAC_PI_2 - v.abs() < WALL_ANGLE => Some((
                    1.0 - (FRAC_PI_2 - v.abs()) / WALL_ANGLE,
                    format!(
                        "the out-of-plane angle {joined} has reached {:.1}°",
                        v.to_degrees()
                    ),
                )),
                _ => None,
            };
            if let Some(c) = candidate
                && worst.as_ref().is_none_or(|w| c.0 > w.0)
            {
                worst = Some(c);
            }
        }
        worst.map_or_else(fold, |w| w.1)
    }

    /// The Jacobian of the block's coordinates and held primitives at
    /// `positions`: rows = coordinates then held primitives, columns = x, y, z
    /// of the block's atoms; column-major.
    fn jacobian(&self, positions: &[[f64; 3]]) -> Result<Mat<f64>, DicError> {
        let n = self.atoms.len();
        let rows = self.len() + self.n_held();
        let mut j = Mat::<f64>::zeros(rows, 3 * n);
        let mut row = 0;
        if let Some(rigid) = &self.rigid {
            let (_, gradients) = rigid.values_and_rows(&self.whole(positions))?;
            for g in &gradients {
                for (l, v) in g.iter().enumerate() {
                    for c in 0..3 {
                        j[(row, 3 * l + c)] = v[c];
                    }
                }
                row += 1;
            }
        }
        if let Some(dic) = &self.dic {
            let b = dic.primitives().b_sparse_at(&dic.geometry(positions))?;
            let k = dic.len();
            let local = dic.local();
            let coefficients = dic.coefficients();
            for r in 0..b.n_rows() {
                let u = coefficients.col_as_slice(r);
                for (atom, g) in b.row(r) {
                    let la = local[atom];
                    for c in 0..3 {
                        if g[c] == 0.0 {
                            continue;
                        }
                        let column = &mut j.col_as_slice_mut(3 * la + c)[row..row + k];
                        for (x, ur) in column.iter_mut().zip(u) {
                            *x += g[c] * ur;
                        }
                    }
                }
            }
            row += k;
            for &h in dic.held() {
                for (atom, g) in b.row(h) {
                    let la = local[atom];
                    for c in 0..3 {
                        j[(row, 3 * la + c)] += g[c];
                    }
                }
                row += 1;
            }
        }
        if self.kind == BlockKind::Cartesian {
            for i in 0..3 * n {
                j[(i, i)] = 1.0;
            }
        }
        Ok(j)
    }
}

/// Coordinate values and primitive differences at one geometry.
#[derive(Clone, Debug)]
struct Tracked {
    values: Vec<f64>,
    q: Vec<f64>,
    dq: Vec<f64>,
}

/// J and the Cholesky factor of J Jᵀ: the least-norm solutions of J x = r.
#[derive(Clone, Debug)]
pub(crate) struct Factor {
    j: Mat<f64>,
    llt: Option<Llt<f64>>,
    block: usize,
}

impl Factor {
    /// Factor J Jᵀ (only its lower half is formed: half the work of J · Jᵀ).
    fn new(j: Mat<f64>, block: usize) -> Result<Self, DicError> {
        if j.nrows() == 0 {
            return Ok(Self {
                j,
                llt: None,
                block,
            });
        }
        let mut gram = Mat::<f64>::zeros(j.nrows(), j.nrows());
        triangular::matmul(
            gram.as_mut(),
            BlockStructure::TriangularLower,
            Accum::Replace,
            j.as_ref(),
            BlockStructure::Rectangular,
            j.transpose(),
            BlockStructure::Rectangular,
            1.0,
            Par::Seq,
        );
        let llt = gram
            .llt(Side::Lower)
            .map_err(|_| DicError::SingularJacobian { block })?;
        Ok(Self {
            j,
            llt: Some(llt),
            block,
        })
    }

    /// x = Jᵀ (J Jᵀ)⁻¹ r.
    fn solve(&self, r: &[f64]) -> Result<Vec<f64>, DicError> {
        let Some(llt) = &self.llt else {
            return Ok(vec![0.0; self.j.ncols()]);
        };
        let rhs = Mat::<f64>::from_fn(r.len(), 1, |i, _| r[i]);
        let y = llt.solve(&rhs);
        let x = self.j.transpose() * &y;
        let x: Vec<f64> = (0..x.nrows()).map(|i| x[(i, 0)]).collect();
        if x.iter().any(|v| !v.is_finite()) {
            return Err(DicError::SingularJacobian { block: self.block });
        }
        Ok(x)
    }
}

/// The Jacobians of a coordinate system at one structure, factored: the
/// first-order Cartesian image of any step, and the first Newton iteration
/// of its back-transformation, without factoring again.
#[derive(Clone, Debug)]
pub struct Linearization {
    positions: Vec<[f64; 3]>,
    factors: Vec<Option<Factor>>,
}

/// The generalized inverse B̃ᵀ (B̃ B̃ᵀ)⁻¹ of a matrix with full row rank.
pub fn generalized_inverse(b: MatRef<'_, f64>) -> Result<Mat<f64>, DicError> {
    if b.nrows() == 0 {
        return Ok(Mat::zeros(b.ncols(), 0));
    }
    let gram = b * b.transpose();
    let llt = gram
        .llt(Side::Lower)
        .map_err(|_| DicError::SingularJacobian { block: 0 })?;
    let identity = Mat::<f64>::identity(b.nrows(), b.nrows());
    Ok(b.transpose() * llt.solve(&identity))
}

/// Intermediate targets of the continuation are reached to this (Å, rad):
/// they only need to be close enough for the next Newton solve to start from.
const INTERMEDIATE_TOLERANCE: f64 = 1e-6;

/// A bond shorter than this (Å) is a wall of the coordinate map.
const WALL_BOND: f64 = 0.3;

/// A bend (or out-of-plane angle) closer than this (rad, 20°) to the edge of
/// its range is a wall of the coordinate map: near 180° the bend and every
/// torsion through it lose their derivatives.
const WALL_ANGLE: f64 = 0.35;

/// A failed Newton solve: iterations used, the residual left, and how much
/// longer the last correction was than that residual.
struct Failure {
    used: usize,
    residual: f64,
    amplification: f64,
}

/// What a back-transformation did.
#[derive(Clone, Debug, PartialEq)]
pub struct BackTransform {
    /// The structure at the requested coordinates (fixed atoms untouched).
    pub structure: Structure,
    /// Newton iterations of the block that needed most.
    pub iterations: usize,
    /// Largest absolute coordinate residual left (Å or rad).
    pub residual: f64,
}

/// Counts of a coordinate system by type.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Subsystem translations.
    pub translations: usize,
    /// Subsystem rotations.
    pub rotations: usize,
    /// Delocalized internal coordinates.
    pub internal: usize,
    /// Cartesian coordinates of atoms in no subsystem.
    pub cartesian: usize,
    /// Primitives held by constraints (not coordinates).
    pub held: usize,
}

impl Counts {
    /// Coordinates in all.
    pub fn total(&self) -> usize {
        self.translations + self.rotations + self.internal + self.cartesian
    }
}

/// Curvilinear coordinates of a structure: DICs (one block over all free
/// atoms) or CDICs (subsystems plus Cartesian atoms). Fixed atoms have no
/// coordinates and never move.
#[derive(Clone, Debug, PartialEq)]
pub struct CoordinateSystem {
    n_atoms: usize,
    blocks: Vec<Block>,
    coordinates: Vec<Coordinate>,
    starts: Vec<usize>,
    back_transform: BackTransformOptions,
}

impl CoordinateSystem {
    /// DICs of all free atoms of `structure` together (`--coords dic`).
    pub fn dic(structure: &Structure, options: &DicOptions) -> Result<Self, DicError> {
        options.validate()?;
        structure.validate()?;
        let free = structure.free_indices();
        let mut blocks = Vec::new();
        if !free.is_empty() {
            let dic = DicBasis::build(structure, &free, options)?;
            blocks.push(Block {
                kind: BlockKind::Internal,
                atoms: dic.atoms().to_vec(),
                offsets: dic.offsets().to_vec(),
                dic: Some(dic),
                rigid: None,
                reference: Vec::new(),
            });
        }
        Ok(Self::from_blocks(structure.len(), blocks, options))
    }

    /// CDICs: each of `subsystems` (global atom indices; fixed atoms are
    /// dropped) gets 3 translations, its rotations and its DICs; free atoms
    /// in no subsystem keep Cartesian coordinates.
    ///
    /// Every subsystem must be complete (3 + rotations + DICs = 3 Nₐ), so the
    /// whole set has exactly 3 × (free atoms) coordinates.
    pub fn cdic(
        structure: &Structure,
        subsystems: &[Vec<usize>],
        options: &DicOptions,
    ) -> Result<Self, DicError> {
        options.validate()?;
        structure.validate()?;
        let n = structure.len();
        let mut owner = vec![usize::MAX; n];
        let mut blocks = Vec::new();
        for (s, atoms) in subsystems.iter().enumerate() {
            if let Some(&index) = atoms.iter().find(|&&a| a >= n) {
                return Err(DicError::AtomIndex { index, n_atoms: n });
            }
            let mut free: Vec<usize> = atoms
                .iter()
                .copied()
                .filter(|&a| !structure.fixed[a])
                .collect();
            free.sort_unstable();
            free.dedup();
            if free.is_empty() {
                return Err(DicError::EmptySubsystem { subsystem: s });
            }
            for &a in &free {
                if owner[a] != usize::MAX {
                    return Err(DicError::OverlappingSubsystems {
                        atom: a,
                        first: owner[a],
                        second: s,
                    });
                }
                owner[a] = s;
            }
            let dic = DicBasis::build(structure, &free, options)?;
            let whole: Vec<[f64; 3]> = free
                .iter()
                .zip(dic.offsets())
                .map(|(&a, o)| {
                    let p = structure.positions[a];
                    [p[0] + o[0], p[1] + o[1], p[2] + o[2]]
                })
                .collect();
            let masses: Vec<f64> = free.iter().map(|&a| structure.element(a).mass).collect();
            let rigid = RigidBody::new(&whole, &masses, dic.is_linear())?;
            if rigid.len() + dic.len() != 3 * free.len() {
                return Err(DicError::SubsystemIncomplete {
                    subsystem: s,
                    atoms: free.len(),
                    translations: 3,
                    rotations: rigid.n_rotations(),
                    internal: dic.len(),
                    expected: 3 * free.len(),
                });
            }
            blocks.push(Block {
                kind: BlockKind::Subsystem,
                atoms: free,
                offsets: dic.offsets().to_vec(),
                dic: Some(dic),
                rigid: Some(rigid),
                reference: Vec::new(),
            });
        }
        let rest: Vec<usize> = (0..n)
            .filter(|&a| !structure.fixed[a] && owner[a] == usize::MAX)
            .collect();
        if !rest.is_empty() {
            blocks.push(Block {
                kind: BlockKind::Cartesian,
                reference: rest.iter().map(|&a| structure.positions[a]).collect(),
                offsets: vec![[0.0; 3]; rest.len()],
                atoms: rest,
                dic: None,
                rigid: None,
            });
        }
        Ok(Self::from_blocks(n, blocks, options))
    }

    fn from_blocks(n_atoms: usize, blocks: Vec<Block>, options: &DicOptions) -> Self {
        let mut system = Self {
            n_atoms,
            blocks,
            coordinates: Vec::new(),
            starts: Vec::new(),
            back_transform: options.back_transform,
        };
        system.layout();
        system
    }

    fn layout(&mut self) {
        self.coordinates.clear();
        self.starts.clear();
        for (b, block) in self.blocks.iter().enumerate() {
            self.starts.push(self.coordinates.len());
            for axis in 0..block.n_translations() {
                self.coordinates
                    .push(Coordinate::Translation { block: b, axis });
            }
            for axis in 0..block.n_rotations() {
                self.coordinates
                    .push(Coordinate::Rotation { block: b, axis });
            }
            for index in 0..block.n_internal() {
                self.coordinates
                    .push(Coordinate::Internal { block: b, index });
            }
            if block.kind == BlockKind::Cartesian {
                for &atom in &block.atoms {
                    for axis in 0..3 {
                        self.coordinates.push(Coordinate::Cartesian {
                            block: b,
                            atom,
                            axis,
                        });
                    }
                }
            }
        }
        self.starts.push(self.coordinates.len());
    }

    /// Replace the DICs of block `block` (e.g. by a constrained basis over the same atoms).
    pub fn set_basis(&mut self, block: usize, basis: DicBasis) -> Result<(), DicError> {
        let Some(target) = self.blocks.get_mut(block) else {
            return Err(DicError::Length {
                what: "block index",
                expected: self.blocks.len(),
                found: block,
            });
        };
        if target.dic.is_none() || basis.atoms() != target.atoms.as_slice() {
            return Err(DicError::InvalidBasis {
                rows: basis.primitives().len(),
                reason: format!("block {block} has no DICs over the same atoms"),
            });
        }
        target.dic = Some(basis);
        self.layout();
        Ok(())
    }

    /// Number of atoms of the structure.
    pub fn n_atoms(&self) -> usize {
        self.n_atoms
    }

    /// Number of coordinates.
    pub fn len(&self) -> usize {
        self.coordinates.len()
    }

    /// `true` without any coordinate (every atom fixed).
    pub fn is_empty(&self) -> bool {
        self.coordinates.is_empty()
    }

    /// The blocks.
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }

    /// What each coordinate is, in order.
    pub fn coordinates(&self) -> &[Coordinate] {
        &self.coordinates
    }

    /// Index range of block `block`'s coordinates.
    pub fn block_range(&self, block: usize) -> std::ops::Range<usize> {
        self.starts[block]..self.starts[block + 1]
    }

    /// Coordinates by type.
    pub fn counts(&self) -> Counts {
        let mut c = Counts::default();
        for b in &self.blocks {
            c.translations += b.n_translations();
            c.rotations += b.n_rotations();
            c.internal += b.n_internal();
            c.cartesian += b.n_cartesian();
            c.held += b.n_held();
        }
        c
    }

    /// The back-transformation settings.
    pub fn back_transform_options(&self) -> &BackTransformOptions {
        &self.back_transform
    }

    fn check(&self, structure: &Structure) -> Result<(), DicError> {
        if structure.len() != self.n_atoms {
            return Err(DicError::Length {
                what: "structure atoms",
                expected: self.n_atoms,
                found: structure.len(),
            });
        }
        Ok(())
    }

    /// Coordinate values of `structure` relative to the reference geometry
    /// (Å, rad; zero at the reference).
    pub fn values(&self, structure: &Structure) -> Result<Vec<f64>, DicError> {
        self.check(structure)?;
        let mut values = Vec::with_capacity(self.len());
        for block in &self.blocks {
            values.extend(block.evaluate(&structure.positions, None)?.values);
        }
        Ok(values)
    }

    /// B̃ = ∂d/∂x at `structure`: coordinates × 3N (x, y, z of every atom;
    /// zero columns for atoms without coordinates).
    pub fn wilson_b(&self, structure: &Structure) -> Result<Mat<f64>, DicError> {
        self.check(structure)?;
        let mut b = Mat::<f64>::zeros(self.len(), 3 * self.n_atoms);
        for (index, block) in self.blocks.iter().enumerate() {
            let j = block.jacobian(&structure.positions)?;
            let start = self.starts[index];
            for r in 0..block.len() {
                for (l, &a) in block.atoms.iter().enumerate() {
                    for c in 0..3 {
                        b[(start + r, 3 * a + c)] = j[(r, 3 * l + c)];
                    }
                }
            }
        }
        Ok(b)
    }

    fn check_step(&self, delta: &[f64]) -> Result<(), DicError> {
        if delta.len() != self.len() {
            return Err(DicError::Length {
                what: "coordinate step",
                expected: self.len(),
                found: delta.len(),
            });
        }
        if delta.iter().any(|x| !x.is_finite()) {
            return Err(DicError::InvalidOption {
                name: "coordinate step",
                value: f64::NAN,
                expected: "finite values",
            });
        }
        Ok(())
    }

    /// The Cartesian displacement (Å per atom) of a coordinate step `delta`
    /// to first order: B̃⁻¹ Δd with the generalized inverse at `structure`,
    /// held primitives kept to first order. Atoms without coordinates get zero.
    pub fn cartesian_step(
        &self,
        structure: &Structure,
        delta: &[f64],
    ) -> Result<Vec<[f64; 3]>, DicError> {
        let linearization = self.linearize(structure)?;
        self.linear_step(&linearization, delta)
    }

    /// B̃ at `structure`, factored for [`CoordinateSystem::linear_step`] and
    /// [`CoordinateSystem::back_transform_linearized`].
    pub fn linearize(&self, structure: &Structure) -> Result<Linearization, DicError> {
        self.check(structure)?;
        let mut factors = Vec::with_capacity(self.blocks.len());
        for (index, block) in self.blocks.iter().enumerate() {
            factors.push(if block.kind == BlockKind::Cartesian {
                None
            } else {
                Some(Factor::new(block.jacobian(&structure.positions)?, index)?)
            });
        }
        Ok(Linearization {
            positions: structure.positions.clone(),
            factors,
        })
    }

    /// The first-order Cartesian displacement B̃⁻¹ Δd (Å per atom) at the
    /// structure of `linearization` (see [`CoordinateSystem::cartesian_step`]).
    pub fn linear_step(
        &self,
        linearization: &Linearization,
        delta: &[f64],
    ) -> Result<Vec<[f64; 3]>, DicError> {
        self.check_step(delta)?;
        if linearization.factors.len() != self.blocks.len() {
            return Err(DicError::Length {
                what: "linearization blocks",
                expected: self.blocks.len(),
                found: linearization.factors.len(),
            });
        }
        let mut step = vec![[0.0; 3]; self.n_atoms];
        for (index, block) in self.blocks.iter().enumerate() {
            let range = self.block_range(index);
            match &linearization.factors[index] {
                None => {
                    for (l, &a) in block.atoms.iter().enumerate() {
                        step[a] = [
                            delta[range.start + 3 * l],
                            delta[range.start + 3 * l + 1],
                            delta[range.start + 3 * l + 2],
                        ];
                    }
                }
                Some(factor) => {
                    let mut rhs = delta[range].to_vec();
                    rhs.resize(block.len() + block.n_held(), 0.0);
                    let dx = factor.solve(&rhs)?;
                    for (l, &a) in block.atoms.iter().enumerate() {
                        step[a] = [dx[3 * l], dx[3 * l + 1], dx[3 * l + 2]];
                    }
                }
            }
        }
        Ok(step)
    }

    /// The structure whose coordinates are those of `structure` plus `delta`,
    /// found by Newton iteration x ← x + B̃⁻¹ (d_target − d(x)) with B̃
    /// recomputed every iteration (Baker 1999); held primitives keep the
    /// values they have in `structure`.
    ///
    /// Converged when every residual is below `residual_tolerance` and the
    /// last correction below `step_tolerance` (see [`BackTransformOptions`]).
    /// A Newton step that would increase the residual norm is halved (up to
    /// `max_halvings` times). When a Newton solve fails all the same, the
    /// step Δd is followed in parts along d₀ + t Δd (continuation, the part
    /// halved after each failure and doubled after each success, intermediate
    /// targets to 1e-6); if the part falls below `min_portion` of the step (1/1024 by default), or the
    /// iterations of all solves exceed 8 × `max_iterations`, the result is
    /// [`DicError::NoConvergence`], never a silently wrong geometry.
    pub fn back_transform(
        &self,
        structure: &Structure,
        delta: &[f64],
    ) -> Result<BackTransform, DicError> {
        self.back_transform_with(structure, delta, None)
    }

    /// [`CoordinateSystem::back_transform`] whose first Newton iteration
    /// uses `linearization` (which must be of `structure`) instead of
    /// factoring B̃ again.
    pub fn back_transform_linearized(
        &self,
        structure: &Structure,
        delta: &[f64],
        linearization: &Linearization,
    ) -> Result<BackTransform, DicError> {
        if linearization.positions != structure.positions
            || linearization.factors.len() != self.blocks.len()
        {
            return Err(DicError::InvalidOption {
                name: "linearization",
                value: f64::NAN,
                expected: "a linearization of the structure being back-transformed",
            });
        }
        self.back_transform_with(structure, delta, Some(linearization))
    }

    fn back_transform_with(
        &self,
        structure: &Structure,
        delta: &[f64],
        linearization: Option<&Linearization>,
    ) -> Result<BackTransform, DicError> {
        self.check(structure)?;
        self.check_step(delta)?;
        let mut positions = structure.positions.clone();
        let mut iterations = 0;
        let mut residual: f64 = 0.0;
        for (index, block) in self.blocks.iter().enumerate() {
            let range = self.block_range(index);
            let first = linearization.and_then(|l| l.factors[index].as_ref());
            let (i, r) =
                self.back_transform_block(index, block, &mut positions, &delta[range], first)?;
            iterations = iterations.max(i);
            residual = residual.max(r);
        }
        let mut out = structure.clone();
        out.positions = positions;
        Ok(BackTransform {
            structure: out,
            iterations,
            residual,
        })
    }

    fn back_transform_block(
        &self,
        index: usize,
        block: &Block,
        positions: &mut [[f64; 3]],
        delta: &[f64],
        first: Option<&Factor>,
    ) -> Result<(usize, f64), DicError> {
        if block.kind == BlockKind::Cartesian {
            // Cartesian coordinates are linear: one exact step.
            for (l, &a) in block.atoms.iter().enumerate() {
                for c in 0..3 {
                    positions[a][c] += delta[3 * l + c];
                }
            }
            return Ok((0, 0.0));
        }
        let options = &self.back_transform;
        let start = block.evaluate(positions, None)?;
        let held: Vec<usize> = block.dic.as_ref().map_or(Vec::new(), |d| d.held().to_vec());
        let held_target: Vec<f64> = held.iter().map(|&h| start.dq[h]).collect();
        // Continuation along the straight line d(t) = d₀ + t Δd: the whole
        // step first; when Newton fails (a strongly curved stretch of the
        // path, or the first linear step running into a degenerate
        // primitive), the remaining part is halved and the intermediate
        // targets are reached one after the other, each from the last.
        let mut x = positions.to_vec();
        let mut tracked = start.clone();
        let mut done = 0.0_f64;
        let mut portion = 1.0_f64;
        let mut iterations = 0;
        loop {
            let t = (done + portion).min(1.0);
            let last = t >= 1.0;
            let target: Vec<f64> = start
                .values
                .iter()
                .zip(delta)
                .map(|(v, d)| v + t * d)
                .collect();
            let tolerance = if last {
                (options.residual_tolerance, options.step_tolerance)
            } else {
                (INTERMEDIATE_TOLERANCE, f64::INFINITY)
            };
            let mut trial_x = x.clone();
            // The factorization at the start serves while x is the start.
            let start_factor = if done == 0.0 { first } else { None };
            let goal = NewtonGoal {
                target: &target,
                held: &held,
                held_target: &held_target,
                residual_tolerance: tolerance.0,
                step_tolerance: tolerance.1,
            };
            let outcome = self.newton(index, block, &mut trial_x, &tracked, &goal, start_factor);
            match outcome {
                Ok((used, residual, reached)) => {
                    iterations += used;
                    x = trial_x;
                    tracked = reached;
                    done = t;
                    if last {
                        positions.copy_from_slice(&x);
                        return Ok((iterations, residual));
                    }
                    portion = (2.0 * portion).min(1.0 - done);
                }
                Err(Failure {
                    used,
                    residual,
                    amplification,
                }) => {
                    iterations += used;
                    portion *= 0.5;
                    // Stalled: not even 1/1024 of the rest can be followed
                    // from the last point reached. That point is exact, so
                    // the step is unreachable along its path from there.
                    if portion < options.min_portion && done > 0.0 {
                        return Err(DicError::Unreachable {
                            reached: done,
                            reason: block.wall(&x, amplification),
                        });
                    }
                    if portion < options.min_portion || iterations >= options.max_iterations * 8 {
                        return Err(DicError::NoConvergence {
                            iterations,
                            residual,
                        });
                    }
                }
            }
        }
    }

    /// Newton iterations from `positions` towards `target` (and the held
    /// primitives at `held_target`), with step halving.
    fn newton(
        &self,
        index: usize,
        block: &Block,
        positions: &mut [[f64; 3]],
        from: &Tracked,
        goal: &NewtonGoal<'_>,
        first: Option<&Factor>,
    ) -> Result<(usize, f64, Tracked), Failure> {
        let NewtonGoal {
            target,
            held,
            held_target,
            residual_tolerance,
            step_tolerance,
        } = *goal;
        let options = &self.back_transform;
        let residual_of = |t: &Tracked| -> Vec<f64> {
            let mut r: Vec<f64> = target.iter().zip(&t.values).map(|(a, b)| a - b).collect();
            r.extend(held.iter().zip(held_target).map(|(&h, x)| x - t.dq[h]));
            r
        };
        let max_abs = |r: &[f64]| r.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let norm = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>().sqrt();
        let mut current = from.clone();
        let mut r = residual_of(&current);
        let mut last_step = f64::INFINITY;
        for iteration in 0..options.max_iterations {
            if max_abs(&r) < residual_tolerance && last_step < step_tolerance {
                return Ok((iteration, max_abs(&r), current));
            }
            let fail = |residual, amplification| Failure {
                used: iteration + 1,
                residual,
                amplification,
            };
            let dx = match (iteration, first) {
                (0, Some(factor)) => factor.solve(&r),
                _ => block
                    .jacobian(positions)
                    .and_then(|j| Factor::new(j, index))
                    .and_then(|factor| factor.solve(&r)),
            }
            .map_err(|_| fail(max_abs(&r), f64::INFINITY))?;
            let mut alpha = 1.0;
            let mut halvings = 0;
            loop {
                let mut trial = positions.to_vec();
                for (l, &a) in block.atoms.iter().enumerate() {
                    for c in 0..3 {
                        trial[a][c] += alpha * dx[3 * l + c];
                    }
                }
                // A primitive that becomes undefined on the way counts as a
                // step too long, as does a residual that grows.
                if let Ok(t) = block.evaluate(&trial, Some(&current)) {
                    let rt = residual_of(&t);
                    if norm(&rt) < norm(&r) || max_abs(&rt) < residual_tolerance {
                        positions.copy_from_slice(&trial);
                        current = t;
                        r = rt;
                        break;
                    }
                }
                halvings += 1;
                if halvings > options.max_halvings {
                    return Err(fail(max_abs(&r), norm(&dx) / norm(&r).max(1e-300)));
                }
                alpha *= 0.5;
            }
            last_step = alpha * dx.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        }
        if max_abs(&r) < residual_tolerance && last_step < step_tolerance {
            return Ok((options.max_iterations, max_abs(&r), current));
        }
        Err(Failure {
            used: options.max_iterations,
            residual: max_abs(&r),
            amplification: 0.0,
        })
    }
}

/// The connected fragments (over covalent bonds) of the free atoms of
/// `structure`: the default subsystems of a CDIC set.
pub fn free_fragments(
    structure: &Structure,
    options: &DicOptions,
) -> Result<Vec<Vec<usize>>, DicError> {
    let free = structure.free_indices();
    if free.is_empty() {
        return Ok(Vec::new());
    }
    let internals = InternalsOptions {
        atoms: Some(free),
        join_fragments: false,
        ..options.internals.clone()
    };
    Ok(Connectivity::build(structure, &internals)?
        .fragments()
        .to_vec())
}

/// Where one Newton solve of the back-transformation is going: the DIC
/// values `target`, the held (constrained) primitives `held` at the values
/// `held_target`, and when it has arrived (largest residual below
/// `residual_tolerance`, last Cartesian step below `step_tolerance`, Å).
#[derive(Clone, Copy)]
struct NewtonGoal<'a> {
    target: &'a [f64],
    held: &'a [usize],
    held_target: &'a [f64],
    residual_tolerance: f64,
    step_tolerance: f64,
}
