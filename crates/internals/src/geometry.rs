//! Positions of atoms and their periodic images, and the 3-vector algebra of
//! the primitives.

use atoms::{Cell, Structure};

use crate::error::InternalsError;

/// An integer lattice translation (multiples of the cell vectors a, b, c).
pub type Shift = [i32; 3];

/// One atom or one of its periodic images: position = r\[atom\] + shift · cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Site {
    /// Global atom index.
    pub atom: usize,
    /// Lattice shift of the image (zero without periodicity).
    pub shift: Shift,
}

impl Site {
    /// The atom itself, unshifted.
    pub fn atom(atom: usize) -> Self {
        Self {
            atom,
            shift: [0; 3],
        }
    }

    /// Image `shift` of `atom`.
    pub fn image(atom: usize, shift: Shift) -> Self {
        Self { atom, shift }
    }

    /// This site translated by a further lattice shift.
    pub fn shifted(self, by: Shift) -> Self {
        Self {
            atom: self.atom,
            shift: add_shift(self.shift, by),
        }
    }
}

/// Sum of two lattice shifts.
pub fn add_shift(a: Shift, b: Shift) -> Shift {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// Difference of two lattice shifts.
pub fn sub_shift(a: Shift, b: Shift) -> Shift {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Negated lattice shift.
pub fn neg_shift(a: Shift) -> Shift {
    [-a[0], -a[1], -a[2]]
}

/// Cartesian positions (Å) with the lattice that turns a [`Site`] into a position.
///
/// The lattice vectors are taken as stored in the cell; shifts along
/// non-periodic axes are always zero, so a zero vector there does no harm.
#[derive(Clone, Copy, Debug)]
pub struct Geometry<'a> {
    positions: &'a [[f64; 3]],
    lattice: [[f64; 3]; 3],
}

impl<'a> Geometry<'a> {
    /// Positions in Å and, for periodic systems, the cell.
    pub fn new(positions: &'a [[f64; 3]], cell: Option<&Cell>) -> Self {
        Self {
            positions,
            lattice: cell.map_or([[0.0; 3]; 3], |c| *c.vectors()),
        }
    }

    /// The positions and cell of `structure`.
    pub fn of(structure: &'a Structure) -> Self {
        Self::new(&structure.positions, structure.cell.as_ref())
    }

    /// Number of atoms.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// `true` when there are no atoms.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Cartesian position of `site` in Å.
    pub fn position(&self, site: Site) -> Result<[f64; 3], InternalsError> {
        let Some(&r) = self.positions.get(site.atom) else {
            return Err(InternalsError::AtomIndex {
                index: site.atom,
                n_atoms: self.positions.len(),
            });
        };
        if site.shift == [0; 3] {
            return Ok(r);
        }
        let s = site.shift.map(f64::from);
        let l = &self.lattice;
        Ok(std::array::from_fn(|k| {
            r[k] + s[0] * l[0][k] + s[1] * l[1][k] + s[2] * l[2][k]
        }))
    }

    /// Positions of several sites.
    pub(crate) fn positions_of<const K: usize>(
        &self,
        sites: &[Site; K],
    ) -> Result<[[f64; 3]; K], InternalsError> {
        let mut out = [[0.0; 3]; K];
        for (p, s) in out.iter_mut().zip(sites) {
            *p = self.position(*s)?;
        }
        Ok(out)
    }
}

// Small 3-vector algebra; the formulas of the primitives read best with it.

/// a + s·b
pub(crate) fn axpy(a: [f64; 3], s: f64, b: [f64; 3]) -> [f64; 3] {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

pub(crate) fn neg(a: [f64; 3]) -> [f64; 3] {
    [-a[0], -a[1], -a[2]]
}

pub(crate) use atoms::vector::{add, cross, dot, norm, scale, sub};

/// The gradient of f(û) with respect to u, given ∂f/∂û = `g`, for û = u/|u|:
/// the part of g perpendicular to û, divided by |u|.
pub(crate) fn through_unit(g: [f64; 3], unit: [f64; 3], length: f64) -> [f64; 3] {
    scale(axpy(g, -dot(g, unit), unit), 1.0 / length)
}
