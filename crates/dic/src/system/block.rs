//! A block of coordinates: DICs of a set of atoms, a subsystem (translations,
//! rotations and DICs) or Cartesian atoms, evaluated at one geometry.

use faer::Mat;
use internals::Kind;

use crate::basis::DicBasis;
use crate::error::DicError;
use crate::rigid::RigidBody;

use super::BlockKind;

/// A bend (or out-of-plane angle) closer than this (rad, 20°) to the edge of
/// its range is a wall of the coordinate map: near 180° the bend and every
/// torsion through it lose their derivatives.
const WALL_ANGLE: f64 = 0.35;

/// A bond shorter than this (Å) is a wall of the coordinate map.
const WALL_BOND: f64 = 0.3;

/// A set of atoms and its coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    pub(super) kind: BlockKind,
    pub(super) atoms: Vec<usize>,
    pub(super) offsets: Vec<[f64; 3]>,
    pub(super) dic: Option<DicBasis>,
    pub(super) rigid: Option<RigidBody>,
    pub(super) reference: Vec<[f64; 3]>,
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

    pub(super) fn whole(&self, positions: &[[f64; 3]]) -> Vec<[f64; 3]> {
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
    pub(super) fn evaluate(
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
    pub(super) fn wall(&self, positions: &[[f64; 3]], amplification: f64) -> String {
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
    pub(super) fn jacobian(&self, positions: &[[f64; 3]]) -> Result<Mat<f64>, DicError> {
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
pub(super) struct Tracked {
    pub(super) values: Vec<f64>,
    pub(super) q: Vec<f64>,
    pub(super) dq: Vec<f64>,
}
