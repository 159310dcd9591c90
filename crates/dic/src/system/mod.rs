//! A complete curvilinear coordinate system: blocks of DICs, subsystems
//! (translations, rotations and DICs) and Cartesian atoms, with the
//! generalized inverse of B̃ and the iterative back-transformation.

mod back_transform;
mod block;

use atoms::Structure;
use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};
use internals::{Connectivity, Options as InternalsOptions};

use crate::basis::DicBasis;
use crate::error::DicError;
use crate::options::{BackTransformOptions, DicOptions};
use crate::rigid::RigidBody;

use self::back_transform::Factor;
pub use self::block::Block;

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
