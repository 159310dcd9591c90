//! Simulation cells: lattice vectors, fractional coordinates and the exact
//! minimum image for any triclinic cell.
//!
//! A [`Cell`] is three lattice vectors. Its completed vectors (zero vectors
//! on open axes replaced, see [`Cell::completed`]), their inverse and plane
//! spacings are computed once when the cell is made, never per call. A
//! [`Lattice`] is a cell together with the axes that are periodic, checked
//! once, so that hot loops (bond vectors, neighbour lists, structure
//! comparison) map displacements without re-checking or re-inverting.

use serde::{Deserialize, Serialize};

use crate::vector::{cross, dot, norm};

/// The longest displacement, in cells along a periodic axis, whose minimum
/// image [`Lattice::minimum_image`] finds: shifts are `i32`, and this leaves
/// room for the searched shifts on top.
pub const MAX_SHIFT_CELLS: f64 = 1_073_741_824.0;

/// The most candidate shifts [`Lattice::minimum_image`] tries for one
/// displacement (about a second): ±232 cells on each of three periodic axes,
/// ±5000 on two. Only nearly singular cells need more; there the search
/// stops at this budget instead of running for days.
const MAX_CANDIDATES: f64 = 1e8;

/// A cell that cannot be used as asked.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CellError {
    /// The three lattice vectors do not span space (volume ≈ 0).
    #[error("the cell is singular (volume {volume:.3e} Å³): its lattice vectors do not span space")]
    Singular {
        /// The signed cell volume in Å³.
        volume: f64,
    },
    /// A neighbour-search cutoff that is NaN or infinite.
    #[error("the neighbour cutoff must be a finite distance in Å, got {cutoff}")]
    InvalidCutoff {
        /// The cutoff given, in Å.
        cutoff: f64,
    },
    /// A periodic axis has a zero-length lattice vector.
    #[error("axis {axis} is periodic but its lattice vector has zero length")]
    ZeroPeriodicVector {
        /// The axis index (0 = a, 1 = b, 2 = c).
        axis: usize,
    },
}

/// Three lattice vectors in Å, one per row (ASE's convention: `cell[0]` is a).
///
/// Serialized as `{"vectors": [[ax, ay, az], …]}`; two cells are equal when
/// their vectors are. The derived quantities are cached at construction, so
/// the vectors can only be read ([`Cell::vectors`]); make a new cell to change them.
#[derive(Clone, Copy, Serialize, Deserialize)]
#[serde(from = "Vectors", into = "Vectors")]
pub struct Cell {
    vectors: [[f64; 3]; 3],
    /// Which vectors have zero length (shorter than 1e-12 Å).
    zero: [bool; 3],
    /// The completed frame, or why there is none.
    frame: Result<Frame, CellError>,
}

/// The serialized form of a [`Cell`].
#[derive(Serialize, Deserialize)]
struct Vectors {
    vectors: [[f64; 3]; 3],
}

impl From<Vectors> for Cell {
    fn from(v: Vectors) -> Self {
        Cell::new(v.vectors)
    }
}

impl From<Cell> for Vectors {
    fn from(cell: Cell) -> Self {
        Vectors {
            vectors: cell.vectors,
        }
    }
}

impl PartialEq for Cell {
    fn eq(&self, other: &Self) -> bool {
        self.vectors == other.vectors
    }
}

impl std::fmt::Debug for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cell")
            .field("vectors", &self.vectors)
            .finish()
    }
}

/// A cell's completed vectors with what every periodic computation needs.
#[derive(Clone, Copy, Debug)]
struct Frame {
    /// Lattice vectors (rows, Å) with zero vectors replaced by unit normals.
    vectors: [[f64; 3]; 3],
    /// The reciprocal vectors without 2π, as columns: `fractional = r · inverse`.
    inverse: [[f64; 3]; 3],
    /// Lattice-plane spacings of the completed vectors (Å).
    spacings: [f64; 3],
}

/// Signed volume a · (b × c) of three rows (Å³).
fn volume_of(vectors: &[[f64; 3]; 3]) -> f64 {
    let [a, b, c] = *vectors;
    dot(a, cross(b, c))
}

/// The inverse of three lattice rows (reciprocal vectors as columns), or
/// why they do not span space.
fn inverse_of(vectors: &[[f64; 3]; 3]) -> Result<[[f64; 3]; 3], CellError> {
    let [a, b, c] = *vectors;
    let volume = volume_of(vectors);
    let scale = vectors.map(norm).iter().product::<f64>();
    if volume.abs() <= 1e-12 * scale.max(1e-300) || volume == 0.0 || !volume.is_finite() {
        return Err(CellError::Singular { volume });
    }
    // Columns of the inverse are the reciprocal vectors b×c/V, c×a/V, a×b/V.
    let columns = [cross(b, c), cross(c, a), cross(a, b)].map(|v| v.map(|x| x / volume));
    let mut inverse = [[0.0; 3]; 3];
    for (column, vector) in columns.iter().enumerate() {
        for row in 0..3 {
            inverse[row][column] = vector[row];
        }
    }
    Ok(inverse)
}

/// Lattice-plane spacings of three rows (Å): along axis k, the volume over
/// the area spanned by the other two vectors.
fn spacings_of(vectors: &[[f64; 3]; 3]) -> [f64; 3] {
    let [a, b, c] = *vectors;
    let volume = volume_of(vectors).abs();
    [
        volume / norm(cross(b, c)),
        volume / norm(cross(c, a)),
        volume / norm(cross(a, b)),
    ]
}

/// `vectors` with every zero-length row replaced so that the three span
/// space (see [`Cell::completed`]).
fn complete(vectors: [[f64; 3]; 3]) -> Result<[[f64; 3]; 3], CellError> {
    let mut vectors = vectors;
    let lengths = vectors.map(norm);
    let zero: Vec<usize> = (0..3).filter(|&k| lengths[k] < 1e-12).collect();
    match zero.len() {
        0 => {}
        1 => {
            let k = zero[0];
            let normal = cross(vectors[(k + 1) % 3], vectors[(k + 2) % 3]);
            let length = norm(normal);
            if length < 1e-12 {
                return Err(CellError::Singular { volume: 0.0 });
            }
            vectors[k] = normal.map(|x| x / length);
        }
        _ => {
            // Fill the missing directions with the Cartesian axes most
            // orthogonal to what is present, then orthonormalize.
            for &k in &zero {
                let present: Vec<[f64; 3]> = (0..3)
                    .filter(|&m| m != k && norm(vectors[m]) > 1e-12)
                    .map(|m| vectors[m])
                    .collect();
                let mut best = [0.0; 3];
                let mut best_length = -1.0;
                for e in 0..3 {
                    let mut v = [0.0; 3];
                    v[e] = 1.0;
                    for p in &present {
                        let s = dot(v, *p) / dot(*p, *p);
                        for x in 0..3 {
                            v[x] -= s * p[x];
                        }
                    }
                    let length = norm(v);
                    if length > best_length {
                        best_length = length;
                        best = v.map(|x| x / length);
                    }
                }
                vectors[k] = best;
            }
        }
    }
    Ok(vectors)
}

impl Cell {
    /// A cell from its three lattice vectors (rows, Å).
    pub fn new(vectors: [[f64; 3]; 3]) -> Self {
        let frame = complete(vectors).and_then(|completed| {
            Ok(Frame {
                vectors: completed,
                inverse: inverse_of(&completed)?,
                spacings: spacings_of(&completed),
            })
        });
        let zero = vectors.map(|v| norm(v) < 1e-12);
        Self {
            vectors,
            zero,
            frame,
        }
    }

    /// An orthorhombic cell with edge lengths `a`, `b`, `c` in Å.
    pub fn orthorhombic(a: f64, b: f64, c: f64) -> Self {
        Self::new([[a, 0.0, 0.0], [0.0, b, 0.0], [0.0, 0.0, c]])
    }

    /// The lattice vectors a, b, c (rows, Å) as given.
    pub fn vectors(&self) -> &[[f64; 3]; 3] {
        &self.vectors
    }

    /// Signed volume a · (b × c) in Å³.
    pub fn volume(&self) -> f64 {
        volume_of(&self.vectors)
    }

    /// Lengths of a, b and c in Å.
    pub fn lengths(&self) -> [f64; 3] {
        self.vectors.map(norm)
    }

    /// Distances between neighbouring lattice planes (Å): along axis k, the
    /// volume divided by the area spanned by the other two vectors.
    pub fn plane_spacings(&self) -> [f64; 3] {
        spacings_of(&self.vectors)
    }

    /// The reciprocal vectors without 2π, as columns: `fractional = r · inverse`
    /// (computed when the cell was made).
    pub fn inverse(&self) -> Result<[[f64; 3]; 3], CellError> {
        match &self.frame {
            // A complete cell is its own completion.
            Ok(frame) if frame.vectors == self.vectors => Ok(frame.inverse),
            Ok(_) => Err(CellError::Singular {
                volume: self.volume(),
            }),
            Err(_) => inverse_of(&self.vectors),
        }
    }

    /// Cartesian position (Å) of fractional coordinates `fractional`.
    pub fn to_cartesian(&self, fractional: [f64; 3]) -> [f64; 3] {
        cartesian(&self.vectors, fractional)
    }

    /// This cell with every zero-length vector on a non-periodic axis replaced
    /// by a unit vector normal to the others, so that fractional coordinates
    /// exist for slabs and wires written with a zero third vector.
    pub fn completed(&self, pbc: [bool; 3]) -> Result<Cell, CellError> {
        let frame = self.frame(pbc)?;
        Ok(Cell {
            vectors: frame.vectors,
            zero: [false; 3],
            frame: Ok(*frame),
        })
    }

    /// The completed frame, after checking that no periodic axis has a zero vector.
    fn frame(&self, pbc: [bool; 3]) -> Result<&Frame, CellError> {
        if let Some(axis) = (0..3).find(|&k| pbc[k] && self.zero[k]) {
            return Err(CellError::ZeroPeriodicVector { axis });
        }
        self.frame.as_ref().map_err(|error| *error)
    }

    /// Fractional coordinates of Cartesian `r` (Å), given the inverse from [`Cell::inverse`].
    pub fn to_fractional_with(inverse: &[[f64; 3]; 3], r: [f64; 3]) -> [f64; 3] {
        let mut f = [0.0; 3];
        for (column, x) in f.iter_mut().enumerate() {
            *x = r[0] * inverse[0][column] + r[1] * inverse[1][column] + r[2] * inverse[2][column];
        }
        f
    }

    /// This cell with the periodicity `pbc`, checked once: see [`Lattice`].
    pub fn lattice(&self, pbc: [bool; 3]) -> Result<Lattice, CellError> {
        let frame = *self.frame(pbc)?;
        let half_spacing = (0..3)
            .filter(|&k| pbc[k])
            .map(|k| 0.5 * frame.spacings[k])
            .fold(f64::INFINITY, f64::min);
        Ok(Lattice {
            frame,
            pbc,
            half_spacing,
        })
    }

    /// The shortest image of displacement `d` (Å) over the periodic axes, and
    /// the integer lattice shift that was added to reach it: exact for any
    /// cell, see [`Lattice::minimum_image`].
    pub fn minimum_image(
        &self,
        d: [f64; 3],
        pbc: [bool; 3],
    ) -> Result<([f64; 3], [i32; 3]), CellError> {
        if !pbc.iter().any(|&p| p) {
            return Ok((d, [0; 3]));
        }
        Ok(self.lattice(pbc)?.minimum_image(d))
    }
}

/// Σ_k f_k · vectors[k] (Å).
fn cartesian(vectors: &[[f64; 3]; 3], fractional: [f64; 3]) -> [f64; 3] {
    let mut r = [0.0; 3];
    for (k, f) in fractional.iter().enumerate() {
        for (axis, x) in r.iter_mut().enumerate() {
            *x += f * vectors[k][axis];
        }
    }
    r
}

/// A cell and the axes along which it repeats, checked once ([`Cell::lattice`]):
/// the translations r ↦ r + Σ n_k a_k with integer n_k on the periodic axes.
///
/// Its vectors are the completed ones ([`Cell::completed`]), so fractional
/// coordinates exist on open axes too; shifts are only ever made along the
/// periodic ones.
#[derive(Clone, Copy, Debug)]
pub struct Lattice {
    frame: Frame,
    pbc: [bool; 3],
    /// ½ · the smallest plane spacing over the periodic axes, Å.
    half_spacing: f64,
}

impl Lattice {
    /// The completed lattice vectors (rows, Å).
    pub fn vectors(&self) -> &[[f64; 3]; 3] {
        &self.frame.vectors
    }

    /// The lattice vectors (rows, Å) of the periodic axes.
    pub fn periodic_vectors(&self) -> Vec<[f64; 3]> {
        (0..3)
            .filter(|&k| self.pbc[k])
            .map(|k| self.frame.vectors[k])
            .collect()
    }

    /// Periodicity along a, b, c.
    pub fn pbc(&self) -> [bool; 3] {
        self.pbc
    }

    /// The reciprocal vectors without 2π, as columns: `fractional = r · inverse`.
    pub fn inverse(&self) -> &[[f64; 3]; 3] {
        &self.frame.inverse
    }

    /// Lattice-plane spacings (Å) of the completed vectors.
    pub fn plane_spacings(&self) -> [f64; 3] {
        self.frame.spacings
    }

    /// How many cells (⌈cutoff / h_k⌉, as a float) a displacement can be
    /// shifted along each periodic axis and still come within `cutoff` (Å)
    /// of the cell it started from; 0 on open axes.
    pub fn image_reach(&self, cutoff: f64) -> [f64; 3] {
        std::array::from_fn(|k| {
            if self.pbc[k] {
                (cutoff / self.frame.spacings[k]).ceil()
            } else {
                0.0
            }
        })
    }

    /// The number of lattice shifts within [`Lattice::image_reach`] of a
    /// cutoff (Å): Π (2 reach_k + 1), as a float so that it cannot overflow.
    pub fn images_within(&self, cutoff: f64) -> f64 {
        self.image_reach(cutoff)
            .iter()
            .map(|r| 2.0 * r + 1.0)
            .product()
    }

    /// Half the smallest lattice-plane spacing over the periodic axes (Å):
    /// a displacement shorter than this is its own minimum image.
    pub fn half_spacing(&self) -> f64 {
        self.half_spacing
    }

    /// Fractional coordinates of Cartesian `r` (Å).
    pub fn fractional(&self, r: [f64; 3]) -> [f64; 3] {
        Cell::to_fractional_with(&self.frame.inverse, r)
    }

    /// Cartesian position (Å) of fractional coordinates `f`.
    pub fn cartesian(&self, f: [f64; 3]) -> [f64; 3] {
        cartesian(&self.frame.vectors, f)
    }

    /// d + Σ n_k a_k (Å) for the integer shift `n`.
    pub fn shifted(&self, d: [f64; 3], n: [i32; 3]) -> [f64; 3] {
        let mut v = d;
        for (k, vector) in self.frame.vectors.iter().enumerate() {
            if n[k] != 0 {
                let s = f64::from(n[k]);
                for x in 0..3 {
                    v[x] += s * vector[x];
                }
            }
        }
        v
    }

    /// The orthogonal projection (Å) of `d` onto the span of the periodic
    /// lattice vectors: `d` itself when all three axes are periodic.
    fn periodic_part(&self, d: [f64; 3]) -> [f64; 3] {
        let periodic = self.periodic_vectors();
        match periodic.as_slice() {
            [a] => {
                let t = dot(*a, d) / dot(*a, *a);
                a.map(|x| t * x)
            }
            [a, b] => {
                let normal = cross(*a, *b);
                let t = dot(normal, d) / dot(normal, normal);
                std::array::from_fn(|x| d[x] - t * normal[x])
            }
            _ => d,
        }
    }

    /// The shortest image d + Σ n_k a_k of displacement `d` (Å) over integer
    /// shifts n on the periodic axes, and that shift n.
    ///
    /// Exact for every cell, however skewed: the fractional components are
    /// first rounded to the nearest integer, giving an image s with
    /// |f_k(s)| ≤ ½; an image v = s + m·a shorter than s has
    /// |f_k(v)| · h_k ≤ |v| ≤ |s| on each axis (h_k the plane spacing), so
    /// |m_k| ≤ |s| / h_k + ½, and exactly those shifts are searched. When
    /// |s| < ½ min h_k (the common case) the bound is zero and nothing is
    /// searched. Ties within 1e-12 of the squared length keep the rounded image.
    ///
    /// A component along an open axis (a slab's normal) cannot be shifted
    /// away, so the bound uses only the part of s in the plane (or line) of
    /// the periodic vectors, P s: the out-of-plane part of every image is the
    /// same, so |v| ≤ |s| gives |P v| ≤ |P s| and |m_k| ≤ 2 |P s| / h_k.
    /// The smaller of the two bounds is searched, so an atom far above a slab
    /// costs no more than one near it.
    ///
    /// Two limits keep every call finite; beyond them the image returned is
    /// the shortest found, not certainly the shortest. Shifts are `i32`: a
    /// displacement more than [`MAX_SHIFT_CELLS`] cells long along a periodic
    /// axis gets the saturated rounded shift and no search (the neighbour
    /// search refuses such positions first). And at most 10⁸ shifts are
    /// tried (±232 cells per axis with three periodic axes), which only a
    /// nearly singular cell needs.
    pub fn minimum_image(&self, d: [f64; 3]) -> ([f64; 3], [i32; 3]) {
        let f = self.fractional(d);
        let mut base = [0i32; 3];
        let mut saturated = false;
        for k in 0..3 {
            if self.pbc[k] {
                let shift = -f[k].round();
                // NaN too: no search can make such a displacement short.
                saturated |= shift.is_nan() || shift.abs() > MAX_SHIFT_CELLS;
                base[k] = shift.clamp(-MAX_SHIFT_CELLS, MAX_SHIFT_CELLS) as i32;
            }
        }
        let start = self.shifted(d, base);
        let start2 = dot(start, start);
        if saturated || start2 < self.half_spacing * self.half_spacing {
            return (start, base);
        }
        // Every image has the same part off the periodic plane, so images
        // are compared by their in-plane parts: a long out-of-plane part
        // would otherwise swamp their differences in rounding.
        let plane = self.periodic_part(start);
        let plane2 = dot(plane, plane);
        let length = start2.sqrt();
        let in_plane = plane2.sqrt();
        let periodic = self.pbc.iter().filter(|&&p| p).count();
        let most = 0.5 * MAX_CANDIDATES.powf(1.0 / periodic as f64);
        let reach: [i32; 3] = std::array::from_fn(|k| {
            if self.pbc[k] {
                let spacing = self.frame.spacings[k];
                let bound = (length / spacing + 0.5).min(2.0 * in_plane / spacing);
                bound.min(most).floor() as i32
            } else {
                0
            }
        });
        let mut best = (plane2, [0i32; 3]);
        for na in -reach[0]..=reach[0] {
            for nb in -reach[1]..=reach[1] {
                for nc in -reach[2]..=reach[2] {
                    if na == 0 && nb == 0 && nc == 0 {
                        continue;
                    }
                    let candidate = self.shifted(plane, [na, nb, nc]);
                    let length2 = dot(candidate, candidate);
                    if length2 < best.0 - 1e-12 * plane2 {
                        best = (length2, [na, nb, nc]);
                    }
                }
            }
        }
        let total = std::array::from_fn(|k| base[k].saturating_add(best.1[k]));
        (self.shifted(start, best.1), total)
    }

    /// Call `visit(v, n)` with v = d + Σ n_k a_k for every lattice shift n
    /// that could bring d within `cutoff` (Å): |f_k(d) + n_k| ≤ cutoff / h_k
    /// on each periodic axis. Every image shorter than `cutoff` is visited;
    /// some longer ones may be.
    pub fn for_each_image(
        &self,
        d: [f64; 3],
        cutoff: f64,
        mut visit: impl FnMut([f64; 3], [i32; 3]),
    ) {
        let f = self.fractional(d);
        let range = |k: usize| -> (i32, i32) {
            if self.pbc[k] {
                let reach = cutoff / self.frame.spacings[k];
                (
                    (-f[k] - reach).ceil() as i32,
                    (-f[k] + reach).floor() as i32,
                )
            } else {
                (0, 0)
            }
        };
        let (r0, r1, r2) = (range(0), range(1), range(2));
        for n0 in r0.0..=r0.1 {
            for n1 in r1.0..=r1.1 {
                for n2 in r2.0..=r2.1 {
                    let n = [n0, n1, n2];
                    visit(self.shifted(d, n), n);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn inverse_maps_lattice_vectors_to_unit_fractions() -> Result<(), CellError> {
        let cell = Cell::new([[3.0, 0.0, 0.0], [1.5, 2.6, 0.0], [0.3, 0.2, 7.0]]);
        let inverse = cell.inverse()?;
        for k in 0..3 {
            let f = Cell::to_fractional_with(&inverse, cell.vectors()[k]);
            for m in 0..3 {
                assert_relative_eq!(f[m], if m == k { 1.0 } else { 0.0 }, epsilon = 1e-12);
            }
        }
        Ok(())
    }

    #[test]
    fn minimum_image_beats_naive_rounding_in_a_skewed_cell() -> Result<(), CellError> {
        // A strongly sheared 2-D lattice: rounding fractional coordinates
        // alone returns a longer vector than the true minimum image.
        let cell = Cell::new([[1.0, 0.0, 0.0], [4.6, 1.0, 0.0], [0.0, 0.0, 10.0]]);
        let pbc = [true, true, false];
        let d = [0.3, 0.9, 0.0];
        let (image, _) = cell.minimum_image(d, pbc)?;
        // Brute force over a wide range of shifts.
        let mut best = f64::INFINITY;
        for na in -10..=10 {
            for nb in -10..=10 {
                let s = cell.to_cartesian([f64::from(na), f64::from(nb), 0.0]);
                best = best.min(norm([d[0] + s[0], d[1] + s[1], d[2]]));
            }
        }
        assert_relative_eq!(norm(image), best, epsilon = 1e-12);
        Ok(())
    }

    #[test]
    fn a_displacement_far_along_an_open_axis_has_the_in_plane_minimum_image()
    -> Result<(), CellError> {
        // An atom 10¹² Å above a skewed slab: the bound on the shifts once
        // grew with the whole length and the search never ended.
        let cell = Cell::new([[1.0, 0.0, 0.0], [4.6, 1.0, 0.0], [0.0, 0.0, 10.0]]);
        let pbc = [true, true, false];
        let near = cell.minimum_image([7.3, -3.1, 0.5], pbc)?;
        for z in [1e12, -1e12, 1e300] {
            let (image, shift) = cell.minimum_image([7.3, -3.1, z], pbc)?;
            assert_eq!(shift, near.1, "z = {z}");
            assert_relative_eq!(image[0], near.0[0], epsilon = 1e-12);
            assert_relative_eq!(image[1], near.0[1], epsilon = 1e-12);
            assert_eq!(image[2], z);
        }
        Ok(())
    }

    #[test]
    fn displacements_beyond_the_shift_range_end_without_a_search() -> Result<(), CellError> {
        // More cells than an i32 shift holds, and NaN: a finite answer at
        // once, never an overflow or an endless search.
        let cell = Cell::new([[1.0, 0.0, 0.0], [4.6, 1.0, 0.0], [0.3, 0.2, 1.0]]);
        let lattice = cell.lattice([true; 3])?;
        for x in [1e12, -1e12, 1e300, -1e300] {
            let (_, shift) = lattice.minimum_image([x, 0.5, 0.25]);
            assert!(shift[0].unsigned_abs() <= 1 << 30, "{x}: {shift:?}");
        }
        let (image, _) = lattice.minimum_image([f64::NAN, 0.0, 0.0]);
        assert!(image[0].is_nan());
        Ok(())
    }

    #[test]
    fn zero_vector_on_periodic_axis_is_an_error() {
        let cell = Cell::new([[3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 0.0]]);
        assert!(cell.completed([true, true, false]).is_ok());
        assert_eq!(
            cell.completed([true, true, true]),
            Err(CellError::ZeroPeriodicVector { axis: 2 })
        );
    }
}
