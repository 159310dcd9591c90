//! A curvilinear coordinate system with its constraints applied, built from
//! what a user writes (`--coords cdic --subsystem tag:0 --constrain stretches`).

use atoms::{Selection, Structure};
use dic::{Coordinate, CoordinateSystem, DicBasis, DicOptions, free_fragments};
use internals::{Bend, Kind, OutOfPlane, Primitive, Site, Stretch, Torsion};

use crate::error::ConstraintError;
use crate::parse::Constraint;
use crate::project::project_out;
use crate::shake::{ShakeOptions, deviations, shake};

/// Which curvilinear coordinates to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoordinateKind {
    /// DICs of all free atoms together.
    Dic,
    /// CDICs: subsystems (translations, rotations, DICs) plus Cartesian atoms.
    Cdic,
}

/// Counts of a constrained coordinate system, as `curvhop coords` reports them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    /// DICs before constraints (eigenvectors kept).
    pub unconstrained_dic_count: usize,
    /// DICs after constraints were projected out.
    pub dic_count: usize,
    /// The relative eigenvalue threshold.
    pub eigenvalue_threshold: f64,
    /// Coordinates available to moves: translations + rotations + internal + Cartesian.
    pub count: usize,
    /// Translations not constrained.
    pub translations: usize,
    /// Rotations not constrained.
    pub rotations: usize,
    /// DICs (after constraints).
    pub internal: usize,
    /// Cartesian coordinates of free atoms in no subsystem.
    pub cartesian: usize,
    /// Degrees of freedom removed by constraints: independent constrained
    /// primitives, constrained translations and rotations, 3 per excluded atom.
    pub constrained: usize,
}

/// Constrained primitives of one block: all of them, and their values at
/// the structure the system was built from.
#[derive(Clone, Debug, PartialEq)]
struct Held {
    block: usize,
    rows: Vec<usize>,
}

/// Curvilinear coordinates with constraints: which coordinates a move may
/// use, and the SHAKE correction that keeps constrained primitives exact.
#[derive(Clone, Debug, PartialEq)]
pub struct ConstrainedSystem {
    system: CoordinateSystem,
    available: Vec<bool>,
    held: Vec<Held>,
    structure: Structure,
    summary: Summary,
    shake: ShakeOptions,
}

impl ConstrainedSystem {
    /// Build the coordinates of `structure` and apply `constrain`.
    ///
    /// `subsystems` are atom selections (`tag:0`, …), used with
    /// [`CoordinateKind::Cdic`]; without any, every connected fragment of
    /// free atoms is a subsystem. Atoms selected by `atoms:SEL` constraints
    /// are treated as fixed.
    pub fn build(
        structure: &Structure,
        kind: CoordinateKind,
        subsystems: &[Selection],
        constrain: &[Constraint],
        options: &DicOptions,
    ) -> Result<Self, ConstraintError> {
        structure.validate().map_err(dic::DicError::from)?;
        // Errors name each constraint by its text.
        let constraints: Vec<(String, &Constraint)> =
            constrain.iter().map(|c| (c.to_string(), c)).collect();
        let mut effective = structure.clone();
        let mut excluded = 0;
        for (text, c) in &constraints {
            if let Constraint::Atoms(selection) = c {
                let atoms = selection
                    .indices(structure)
                    .map_err(|e| ConstraintError::Parse {
                        text: text.clone(),
                        reason: e.reason(),
                    })?;
                for a in atoms {
                    if !effective.fixed[a] {
                        effective.fixed[a] = true;
                        excluded += 1;
                    }
                }
            }
        }
        let mut system = match kind {
            CoordinateKind::Dic => {
                if let Some(s) = subsystems.first() {
                    return Err(ConstraintError::Parse {
                        text: s.to_string(),
                        reason: "subsystems need CDICs (`--coords cdic`)".into(),
                    });
                }
                CoordinateSystem::dic(&effective, options)?
            }
            CoordinateKind::Cdic => {
                let groups = if subsystems.is_empty() {
                    free_fragments(&effective, options)?
                } else {
                    subsystems
                        .iter()
                        .map(|selection| selection.indices(&effective))
                        .collect::<Result<_, _>>()?
                };
                CoordinateSystem::cdic(&effective, &groups, options)?
            }
        };
        let unconstrained_dic_count = system.counts().internal;

        // Constrained primitives, per block.
        let mut held = Vec::new();
        let mut independent = 0;
        for block in 0..system.blocks().len() {
            let Some(basis) = system.blocks()[block].dic() else {
                continue;
            };
            let mut basis = basis.clone();
            let mut added = Vec::new();
            for (text, c) in &constraints {
                if let Constraint::Primitive { kind, atoms } = c
                    && atoms.iter().all(|a| basis.atoms().contains(a))
                    && find(&basis, *kind, atoms).is_none()
                {
                    added.push(make_primitive(&effective, *kind, atoms, text)?);
                }
            }
            if !added.is_empty() {
                let mut set = basis.primitives().clone();
                for p in added {
                    set.push(p).map_err(dic::DicError::from)?;
                }
                basis = DicBasis::from_primitives(&effective, set, basis.atoms(), options)?;
            }
            let mut rows = Vec::new();
            for (_, c) in &constraints {
                match c {
                    Constraint::AllOf(kind) => rows.extend(rows_of_kind(&basis, *kind)),
                    Constraint::Primitive { kind, atoms } => {
                        if let Some(r) = find(&basis, *kind, atoms) {
                            rows.push(r);
                        }
                    }
                    _ => {}
                }
            }
            rows.sort_unstable();
            rows.dedup();
            if rows.is_empty() {
                continue;
            }
            let projection = project_out(&basis, &rows);
            independent += projection.independent.len();
            let constrained = basis.with_vectors(
                &effective,
                projection.vectors.as_ref(),
                projection.independent,
            )?;
            system.set_basis(block, constrained)?;
            held.push(Held { block, rows });
        }
        // Every single-primitive constraint must have found its block.
        for (text, c) in &constraints {
            if let Constraint::Primitive { kind, atoms } = c {
                let found = system.blocks().iter().any(|b| {
                    b.dic()
                        .is_some_and(|basis| find(basis, *kind, atoms).is_some())
                });
                if !found {
                    return Err(ConstraintError::NotInOneBlock { text: text.clone() });
                }
            }
        }

        // Rigid constraints: those coordinates are not available to moves.
        let mut available = vec![true; system.len()];
        let mut frozen = 0;
        for (text, c) in &constraints {
            let (wanted, what): (fn(&Coordinate) -> bool, &'static str) = match c {
                Constraint::Translations => (
                    |c| matches!(c, Coordinate::Translation { .. }),
                    "translations",
                ),
                Constraint::Rotations => {
                    (|c| matches!(c, Coordinate::Rotation { .. }), "rotations")
                }
                _ => continue,
            };
            let mut any = false;
            for (i, coordinate) in system.coordinates().iter().enumerate() {
                if wanted(coordinate) {
                    any = true;
                    if available[i] {
                        available[i] = false;
                        frozen += 1;
                    }
                }
            }
            if !any {
                return Err(ConstraintError::NothingToConstrain {
                    text: text.clone(),
                    what,
                });
            }
        }

        let counts = system.counts();
        let mut summary = Summary {
            unconstrained_dic_count,
            dic_count: counts.internal,
            eigenvalue_threshold: options.eigenvalue_threshold,
            internal: counts.internal,
            cartesian: counts.cartesian,
            constrained: independent + frozen + 3 * excluded,
            ..Summary::default()
        };
        for (i, coordinate) in system.coordinates().iter().enumerate() {
            if !available[i] {
                continue;
            }
            match coordinate {
                Coordinate::Translation { .. } => summary.translations += 1,
                Coordinate::Rotation { .. } => summary.rotations += 1,
                _ => {}
            }
        }
        summary.count =
            summary.translations + summary.rotations + summary.internal + summary.cartesian;
        Ok(Self {
            system,
            available,
            held,
            structure: effective,
            summary,
            shake: ShakeOptions::default(),
        })
    }

    /// The coordinate system (constraints projected out of its DICs).
    pub fn system(&self) -> &CoordinateSystem {
        &self.system
    }

    /// The structure as built, with atoms excluded by `atoms:SEL` marked fixed.
    pub fn structure(&self) -> &Structure {
        &self.structure
    }

    /// Indices of the coordinates a move may displace.
    pub fn available(&self) -> Vec<usize> {
        (0..self.available.len())
            .filter(|&i| self.available[i])
            .collect()
    }

    /// Counts for reports.
    pub fn summary(&self) -> &Summary {
        &self.summary
    }

    /// Every constrained primitive: (block, primitive row) pairs.
    pub fn constrained_primitives(&self) -> Vec<(usize, usize)> {
        self.held
            .iter()
            .flat_map(|h| h.rows.iter().map(move |&r| (h.block, r)))
            .collect()
    }

    fn basis(&self, block: usize) -> Result<&DicBasis, ConstraintError> {
        self.system.blocks()[block]
            .dic()
            .ok_or(ConstraintError::Dic(dic::DicError::EmptySubsystem {
                subsystem: block,
            }))
    }

    /// Largest deviation (Å or rad) of a constrained primitive in `moved`
    /// from its value in `start`.
    pub fn violation(&self, start: &Structure, moved: &Structure) -> Result<f64, ConstraintError> {
        let mut worst: f64 = 0.0;
        for h in &self.held {
            let basis = self.basis(h.block)?;
            let targets = values(basis, start, &h.rows)?;
            let d = deviations(basis, moved, &moved.positions, &h.rows, &targets)?;
            worst = d.iter().fold(worst, |m, x| m.max(x.abs()));
        }
        Ok(worst)
    }

    /// Restore every constrained primitive of `moved` to its value in
    /// `start` (SHAKE); an error when that fails to within the tolerance.
    pub fn shake(
        &self,
        start: &Structure,
        moved: &mut Structure,
    ) -> Result<usize, ConstraintError> {
        let mut iterations = 0;
        for h in &self.held {
            let basis = self.basis(h.block)?;
            let targets = values(basis, start, &h.rows)?;
            iterations = iterations.max(shake(basis, moved, &h.rows, &targets, &self.shake)?);
        }
        Ok(iterations)
    }
}

fn values(basis: &DicBasis, s: &Structure, rows: &[usize]) -> Result<Vec<f64>, ConstraintError> {
    let geometry = internals::Geometry::of(s);
    let primitives = basis.primitives().primitives();
    Ok(rows
        .iter()
        .map(|&r| primitives[r].value(&geometry))
        .collect::<Result<_, _>>()?)
}

/// Rows of every primitive of `kind`; for stretches only covalent bonds.
fn rows_of_kind(basis: &DicBasis, kind: Kind) -> Vec<usize> {
    let set = basis.primitives();
    let auxiliary = set.connectivity().auxiliary_pairs();
    set.indices_of(kind)
        .into_iter()
        .filter(|&r| {
            if kind != Kind::Stretch {
                return true;
            }
            let mut atoms = set.primitives()[r].atoms();
            atoms.sort_unstable();
            !auxiliary.iter().any(|pair| pair[..] == atoms[..])
        })
        .collect()
}

/// The row of the primitive of `kind` over `atoms` (either direction along a chain).
fn find(basis: &DicBasis, kind: Kind, atoms: &[usize]) -> Option<usize> {
    let set = basis.primitives();
    set.primitives().iter().position(|p| {
        if p.kind() != kind {
            return false;
        }
        let have = p.atoms();
        match kind {
            Kind::OutOfPlane => {
                have.len() == 4
                    && have[0] == atoms[0]
                    && have[1] == atoms[1]
                    && ((have[2] == atoms[2] && have[3] == atoms[3])
                        || (have[2] == atoms[3] && have[3] == atoms[2]))
            }
            _ => {
                let mut reversed = have.clone();
                reversed.reverse();
                have == atoms || reversed == atoms
            }
        }
    })
}

/// A new primitive over `atoms`, each site at the minimum image of its neighbour in the chain.
fn make_primitive(
    s: &Structure,
    kind: Kind,
    atoms: &[usize],
    text: &str,
) -> Result<Primitive, ConstraintError> {
    let not_in_block = || ConstraintError::NotInOneBlock {
        text: text.to_string(),
    };
    if atoms.iter().any(|&a| a >= s.len() || s.fixed[a]) {
        return Err(not_in_block());
    }
    // Site of `atom` at the minimum image relative to site `from`.
    let image_of = |from: Site, atom: usize| -> Result<Site, ConstraintError> {
        let mut shift = from.shift;
        if let (Some(cell), true) = (s.cell, s.is_periodic()) {
            let pf = s.positions[from.atom];
            let pa = s.positions[atom];
            let lattice = cell.vectors();
            let from_position: [f64; 3] = std::array::from_fn(|k| {
                pf[k]
                    + (0..3)
                        .map(|m| f64::from(from.shift[m]) * lattice[m][k])
                        .sum::<f64>()
            });
            let d: [f64; 3] = std::array::from_fn(|k| pa[k] - from_position[k]);
            let (_, extra) = cell.minimum_image(d, s.pbc).map_err(dic::DicError::from)?;
            shift = extra;
        }
        Ok(Site::image(atom, shift))
    };
    Ok(match kind {
        Kind::Stretch => {
            let a = Site::atom(atoms[0]);
            Stretch::new(a, image_of(a, atoms[1])?).into()
        }
        Kind::Bend => {
            let b = Site::atom(atoms[1]);
            Bend::new(image_of(b, atoms[0])?, b, image_of(b, atoms[2])?).into()
        }
        Kind::Torsion => {
            let j = Site::atom(atoms[1]);
            let k = image_of(j, atoms[2])?;
            Torsion::new(image_of(j, atoms[0])?, j, k, image_of(k, atoms[3])?).into()
        }
        Kind::OutOfPlane => {
            let c = Site::atom(atoms[1]);
            OutOfPlane::new(
                image_of(c, atoms[0])?,
                c,
                image_of(c, atoms[2])?,
                image_of(c, atoms[3])?,
            )
            .into()
        }
        Kind::LinearBend => {
            return Err(ConstraintError::Parse {
                text: text.to_string(),
                reason: "single linear bends cannot be constrained; use linear_bends".into(),
            });
        }
    })
}
