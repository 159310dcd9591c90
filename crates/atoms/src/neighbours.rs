//! Neighbour lists: every pair of atoms (and periodic images) closer than a
//! cutoff, O(N) by a flat Cartesian cell list over the atoms plus the
//! periodic images ("ghosts") that lie within the cutoff of the cell, for
//! cutoffs larger than the cell as well.
//!
//! Each unordered pair appears once, and an atom and its own periodic image
//! once. [`CellList`] keeps all its storage between calls; a [`VerletList`]
//! adds a skin: the pair list built for cutoff + skin stays valid until some
//! atom has moved more than skin / 2, so a local optimizer's small steps
//! reuse it (ASE's `NeighborList` does the same with its default skin of
//! 0.3 Å). [`neighbour_pairs`] is the one-call form with pair vectors and
//! distances, for code that asks once per structure.

use crate::cell::CellError;
use crate::structure::Structure;

/// Why a neighbour list could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NeighbourError {
    /// The cell is unusable for the periodic axes (singular, zero vector).
    #[error("{0}")]
    Cell(CellError),
    /// A periodic axis without a cell.
    #[error("axis {axis} is periodic but the structure has no cell")]
    PeriodicWithoutCell {
        /// The axis index.
        axis: usize,
    },
    /// A position is NaN or infinite.
    #[error("atom {index} has a non-finite position")]
    NonFinite {
        /// The atom's index.
        index: usize,
    },
    /// So many periodic images are within the cutoff that listing them would not fit in memory.
    #[error(
        "{images} periodic images within the {cutoff:.3e} Å cutoff: \
         the cell is far too small for a cutoff this long"
    )]
    TooManyImages {
        /// How many images would be needed.
        images: usize,
        /// The cutoff asked for (Å).
        cutoff: f64,
    },
    /// An atom lies more than [`MAX_CELLS_OUTSIDE`] cells outside the cell
    /// along a periodic axis: its lattice shift cannot be counted.
    #[error(
        "atom {index} lies {cells:.3e} cells outside the cell along periodic axis {axis} \
         (at most {MAX_CELLS_OUTSIDE:.0e} are supported)"
    )]
    FarOutside {
        /// The atom's index.
        index: usize,
        /// The periodic axis.
        axis: usize,
        /// Its fractional coordinate along that axis, rounded down (cells).
        cells: f64,
    },
}

/// The farthest (in cells) an atom may lie outside the cell along a periodic
/// axis. Lattice shifts are `i32`, and a pair's shift is the difference of
/// two atoms' shifts plus an image's: with this bound it cannot overflow.
pub const MAX_CELLS_OUTSIDE: f64 = 1e8;

// Wrapped errors are part of the message, not a `source()`, so a chain
// printed with `{:#}` says each thing once (one policy in every crate).
impl From<CellError> for NeighbourError {
    fn from(error: CellError) -> Self {
        NeighbourError::Cell(error)
    }
}

/// One listed pair: atom `i`, atom `j` displaced by the lattice vector
/// `shift` (Å), so that the pair vector is r_j + shift − r_i.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ListedPair {
    /// First atom.
    pub i: u32,
    /// Second atom (equal to `i` for an atom and its own image).
    pub j: u32,
    /// The lattice translation applied to atom j, in lattice vectors.
    pub lattice_shift: [i32; 3],
    /// The same translation in Å.
    pub shift: [f64; 3],
}

/// The largest number of ghost atoms a list may create (about 100 MB of storage).
const MAX_GHOSTS: usize = 4_000_000;

/// A reusable cell-list builder: every pair closer than the cutoff, images included.
#[derive(Clone, Debug, Default)]
pub struct CellList {
    /// Wrapped atoms then their images: position, atom index, lattice
    /// shift (in lattice vectors) relative to the atom's stored position.
    points: Vec<([f64; 3], u32, [i32; 3])>,
    /// Bin of each point.
    bin_of: Vec<u32>,
    /// Start of each bin in `sorted` (length bins + 1).
    bin_start: Vec<u32>,
    /// Point indices sorted by bin.
    sorted: Vec<u32>,
    /// Insertion points while sorting.
    fill: Vec<u32>,
    /// Pairs from the last build.
    pairs: Vec<ListedPair>,
}

impl CellList {
    /// An empty builder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Pairs closer than `cutoff` (Å) in `structure`, each unordered pair
    /// once (`i < j`, or `i == j` with one of ±shift for an atom's own image).
    pub fn build(
        &mut self,
        structure: &Structure,
        cutoff: f64,
    ) -> Result<&[ListedPair], NeighbourError> {
        self.pairs.clear();
        let n = structure.len().min(structure.positions.len());
        if n == 0 || cutoff.is_nan() || cutoff <= 0.0 {
            return Ok(&self.pairs);
        }
        for (index, p) in structure.positions.iter().enumerate() {
            if !p.iter().all(|x| x.is_finite()) {
                return Err(NeighbourError::NonFinite { index });
            }
        }
        self.collect_points(structure, n, cutoff)?;
        self.find_pairs(n, cutoff, structure);
        Ok(&self.pairs)
    }

    /// Real atoms wrapped into the cell, plus every image within `cutoff` of it.
    fn collect_points(
        &mut self,
        structure: &Structure,
        n: usize,
        cutoff: f64,
    ) -> Result<(), NeighbourError> {
        self.points.clear();
        let pbc = structure.pbc;
        if !structure.is_periodic() {
            for (index, p) in structure.positions.iter().enumerate().take(n) {
                self.points.push((*p, index as u32, [0; 3]));
            }
            return Ok(());
        }
        let lattice = match &structure.cell {
            Some(cell) => cell.lattice(pbc)?,
            None => {
                let axis = pbc.iter().position(|&p| p).unwrap_or(0);
                return Err(NeighbourError::PeriodicWithoutCell { axis });
            }
        };
        let spacings = lattice.plane_spacings();
        // Fractional padding per periodic axis: images this far outside [0, 1) can still be in reach.
        let padding: [f64; 3] =
            std::array::from_fn(|k| if pbc[k] { cutoff / spacings[k] } else { 0.0 });
        let ghosts = lattice.images_within(cutoff) * n as f64;
        if ghosts > MAX_GHOSTS as f64 {
            return Err(NeighbourError::TooManyImages {
                // Saturates beyond usize::MAX.
                images: ghosts as usize,
                cutoff,
            });
        }
        let reach = lattice.image_reach(cutoff).map(|r| r as i32);
        let mut wrapped = Vec::with_capacity(n);
        for (index, p) in structure.positions.iter().take(n).enumerate() {
            let mut f = lattice.fractional(*p);
            let mut offset = [0i32; 3];
            for k in 0..3 {
                if pbc[k] {
                    let floor = f[k].floor();
                    // Also refuses NaN (from fractional coordinates that overflow).
                    if floor.is_nan() || floor.abs() > MAX_CELLS_OUTSIDE {
                        return Err(NeighbourError::FarOutside {
                            index,
                            axis: k,
                            cells: floor,
                        });
                    }
                    f[k] -= floor;
                    offset[k] = floor as i32;
                    if f[k] >= 1.0 {
                        f[k] -= 1.0;
                        offset[k] += 1;
                    }
                }
            }
            wrapped.push((f, offset));
        }
        // Each atom's wrapped copy first, then its images; the shift stored
        // with each point is relative to the atom's stored position.
        for (index, (f, offset)) in wrapped.iter().enumerate() {
            self.points
                .push((lattice.cartesian(*f), index as u32, offset.map(|o| -o)));
        }
        for (index, (f, offset)) in wrapped.iter().enumerate() {
            for a in -reach[0]..=reach[0] {
                for b in -reach[1]..=reach[1] {
                    for c in -reach[2]..=reach[2] {
                        let image = [a, b, c];
                        if image == [0; 3] {
                            continue;
                        }
                        // Open axes have no images (and atoms anywhere along them).
                        let inside = (0..3).all(|k| {
                            let x = f[k] + f64::from(image[k]);
                            !pbc[k] || (x >= -padding[k] && x < 1.0 + padding[k])
                        });
                        if !inside {
                            continue;
                        }
                        let g: [f64; 3] = std::array::from_fn(|k| f[k] + f64::from(image[k]));
                        let shift: [i32; 3] = std::array::from_fn(|k| image[k] - offset[k]);
                        self.points
                            .push((lattice.cartesian(g), index as u32, shift));
                    }
                }
            }
        }
        Ok(())
    }

    /// The bin grid: lower corner, bins per axis and bin edge (≥ cutoff, so
    /// that all neighbours of a point are in the 27 bins around it).
    fn grid(&self, cutoff: f64) -> ([f64; 3], [usize; 3], f64) {
        let mut lower = [f64::INFINITY; 3];
        let mut upper = [f64::NEG_INFINITY; 3];
        for (p, _, _) in &self.points {
            for k in 0..3 {
                lower[k] = lower[k].min(p[k]);
                upper[k] = upper[k].max(p[k]);
            }
        }
        // Coarsen until there are at most a few bins per point, so that
        // sparse gas-phase structures do not allocate huge empty grids.
        let limit = (4 * self.points.len()).max(27);
        let mut edge = cutoff;
        loop {
            let dims: [usize; 3] = std::array::from_fn(|k| {
                let count = ((upper[k] - lower[k]) / edge).floor();
                if count.is_finite() && count < 1e6 {
                    count as usize + 1
                } else {
                    usize::MAX / 8
                }
            });
            let bins = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
            if bins <= limit {
                return (lower, dims, edge);
            }
            edge *= 1.5;
        }
    }

    /// Counting sort of the points into the bins.
    fn bin(&mut self, lower: &[f64; 3], edge: f64, dims: &[usize; 3]) {
        let bins = dims[0] * dims[1] * dims[2];
        self.bin_start.clear();
        self.bin_start.resize(bins + 1, 0);
        self.bin_of.clear();
        for (p, _, _) in &self.points {
            let b = bin_index(p, lower, edge, dims);
            self.bin_of.push(b as u32);
            self.bin_start[b + 1] += 1;
        }
        for b in 0..bins {
            self.bin_start[b + 1] += self.bin_start[b];
        }
        self.sorted.clear();
        self.sorted.resize(self.points.len(), 0);
        // Reuse `fill` storage: the running insertion point of each bin.
        self.fill.clear();
        self.fill.extend_from_slice(&self.bin_start[..bins]);
        for (point, &b) in self.bin_of.iter().enumerate() {
            let slot = &mut self.fill[b as usize];
            self.sorted[*slot as usize] = point as u32;
            *slot += 1;
        }
    }

    fn find_pairs(&mut self, n: usize, cutoff: f64, structure: &Structure) {
        let (lower, dims, edge) = self.grid(cutoff);
        self.bin(&lower, edge, &dims);
        let cutoff2 = cutoff * cutoff;
        // Only periodic structures have shifted pairs, and those were
        // collected with a valid lattice.
        let lattice = structure.lattice().ok().flatten();
        for i in 0..n {
            let first = self.pairs.len();
            let (pi, _, shift_i) = self.points[i];
            let home = bin_coordinates(&pi, &lower, edge, &dims);
            for da in -1i64..=1 {
                let a = home[0] as i64 + da;
                if a < 0 || a >= dims[0] as i64 {
                    continue;
                }
                for db in -1i64..=1 {
                    let b = home[1] as i64 + db;
                    if b < 0 || b >= dims[1] as i64 {
                        continue;
                    }
                    for dc in -1i64..=1 {
                        let c = home[2] as i64 + dc;
                        if c < 0 || c >= dims[2] as i64 {
                            continue;
                        }
                        let bin = ((a as usize * dims[1]) + b as usize) * dims[2] + c as usize;
                        let range = self.bin_start[bin] as usize..self.bin_start[bin + 1] as usize;
                        for &point in &self.sorted[range] {
                            let (pj, j, shift_j) = self.points[point as usize];
                            let j = j as usize;
                            let shift: [i32; 3] = std::array::from_fn(|k| shift_j[k] - shift_i[k]);
                            if j < i || (j == i && shift <= [0; 3]) {
                                continue;
                            }
                            let d = [pj[0] - pi[0], pj[1] - pi[1], pj[2] - pi[2]];
                            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < cutoff2 {
                                self.pairs.push(ListedPair {
                                    i: i as u32,
                                    j: j as u32,
                                    lattice_shift: shift,
                                    shift: match &lattice {
                                        Some(lattice) if shift != [0; 3] => {
                                            lattice.shifted([0.0; 3], shift)
                                        }
                                        _ => [0.0; 3],
                                    },
                                });
                            }
                        }
                    }
                }
            }
            // A canonical order (by j, then shift), independent of the
            // binning, so that sums over pairs do not depend on when the
            // list was built.
            self.pairs[first..].sort_unstable_by_key(|p| (p.j, p.lattice_shift));
        }
    }
}

fn bin_coordinates(p: &[f64; 3], lower: &[f64; 3], edge: f64, dims: &[usize; 3]) -> [usize; 3] {
    std::array::from_fn(|k| (((p[k] - lower[k]) / edge).floor().max(0.0) as usize).min(dims[k] - 1))
}

fn bin_index(p: &[f64; 3], lower: &[f64; 3], edge: f64, dims: &[usize; 3]) -> usize {
    let [a, b, c] = bin_coordinates(p, lower, edge, dims);
    (a * dims[1] + b) * dims[2] + c
}

/// A neighbour list with a skin, rebuilt only when needed.
///
/// [`VerletList::update`] returns pairs closer than cutoff + skin; the
/// caller filters by the true cutoff. The list is rebuilt when the number of
/// atoms, the cell, the periodicity or the cutoff changed, or when some atom
/// has moved more than skin / 2 since the last build (then no pair can have
/// crossed in from beyond cutoff + skin). Pairs are in a canonical order, so
/// the retained pairs are summed in the same order whether or not the list
/// was reused, and results are bit-for-bit reproducible.
#[derive(Clone, Debug)]
pub struct VerletList {
    cells: CellList,
    skin: f64,
    built: Option<Built>,
    pairs: Vec<ListedPair>,
}

#[derive(Clone, Debug, PartialEq)]
struct Built {
    positions: Vec<[f64; 3]>,
    cell: Option<crate::cell::Cell>,
    pbc: [bool; 3],
    cutoff: f64,
}

impl Default for VerletList {
    fn default() -> Self {
        Self::new(0.3)
    }
}

impl VerletList {
    /// A list with a skin of `skin` Å (ASE's default is 0.3 Å).
    pub fn new(skin: f64) -> Self {
        Self {
            cells: CellList::new(),
            skin: if skin.is_finite() { skin.max(0.0) } else { 0.0 },
            built: None,
            pairs: Vec::new(),
        }
    }

    /// Pairs closer than `cutoff` + skin in `structure` (see [`CellList::build`]).
    pub fn update(
        &mut self,
        structure: &Structure,
        cutoff: f64,
    ) -> Result<&[ListedPair], NeighbourError> {
        if !self.still_valid(structure, cutoff) {
            let pairs = self.cells.build(structure, cutoff + self.skin)?;
            self.pairs.clear();
            self.pairs.extend_from_slice(pairs);
            let mut positions = self.built.take().map(|b| b.positions).unwrap_or_default();
            positions.clear();
            positions.extend_from_slice(&structure.positions);
            self.built = Some(Built {
                positions,
                cell: structure.cell,
                pbc: structure.pbc,
                cutoff,
            });
        }
        Ok(&self.pairs)
    }

    fn still_valid(&self, structure: &Structure, cutoff: f64) -> bool {
        let Some(built) = &self.built else {
            return false;
        };
        if built.cutoff != cutoff
            || built.pbc != structure.pbc
            || built.cell != structure.cell
            || built.positions.len() != structure.positions.len()
            || structure.positions.len() != structure.len()
        {
            return false;
        }
        let limit = 0.25 * self.skin * self.skin;
        built
            .positions
            .iter()
            .zip(&structure.positions)
            .all(|(a, b)| {
                let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                // `<` is false for NaN, which forces a rebuild that reports it.
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < limit
            })
    }
}

/// One pair of atoms closer than the cutoff.
///
/// `vector` = r_j + shift · cell − r_i (Å), with positions as stored in the
/// structure. Each unordered pair appears once: `i < j`, or `i == j` for an
/// atom and its own periodic image (then only one of `shift` and `−shift`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pair {
    /// First atom.
    pub i: usize,
    /// Second atom.
    pub j: usize,
    /// Lattice shift applied to atom j (zero on non-periodic axes).
    pub shift: [i32; 3],
    /// r_j + shift · cell − r_i in Å.
    pub vector: [f64; 3],
    /// |vector| in Å.
    pub distance: f64,
}

/// Every pair of atoms (and periodic images) closer than `cutoff` Å, with
/// its vector and distance; none for a cutoff ≤ 0, an error for a NaN or
/// infinite one. One [`CellList`] build: code that lists pairs again and
/// again keeps a [`CellList`] or [`VerletList`] instead.
pub fn neighbour_pairs(structure: &Structure, cutoff: f64) -> Result<Vec<Pair>, NeighbourError> {
    if !cutoff.is_finite() {
        return Err(CellError::InvalidCutoff { cutoff }.into());
    }
    let mut list = CellList::new();
    let listed = list.build(structure, cutoff)?;
    let positions = &structure.positions;
    let mut pairs = Vec::with_capacity(listed.len());
    for p in listed {
        let (i, j) = (p.i as usize, p.j as usize);
        let (pi, pj, t) = (positions[i], positions[j], p.shift);
        let vector = [
            pj[0] + t[0] - pi[0],
            pj[1] + t[1] - pi[1],
            pj[2] + t[2] - pi[2],
        ];
        let distance =
            (vector[0] * vector[0] + vector[1] * vector[1] + vector[2] * vector[2]).sqrt();
        // The list decided on wrapped positions; the stored ones may differ
        // from them by round-off at the cutoff.
        if distance < cutoff {
            pairs.push(Pair {
                i,
                j,
                shift: p.lattice_shift,
                vector,
                distance,
            });
        }
    }
    Ok(pairs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cell::Cell;
    use crate::vector::norm;

    /// All pairs by brute force over a generous range of images.
    fn brute_force(
        structure: &Structure,
        cutoff: f64,
        range: i32,
    ) -> Vec<(usize, usize, [i32; 3])> {
        let cell = structure.cell.unwrap_or(Cell::orthorhombic(1.0, 1.0, 1.0));
        let r: Vec<i32> = (-range..=range).collect();
        let span = |k: usize| if structure.pbc[k] { r.clone() } else { vec![0] };
        let mut found = Vec::new();
        for i in 0..structure.len() {
            for j in i..structure.len() {
                for &a in &span(0) {
                    for &b in &span(1) {
                        for &c in &span(2) {
                            let shift = [a, b, c];
                            if i == j && shift <= [0, 0, 0] {
                                continue;
                            }
                            let s = cell.to_cartesian(shift.map(f64::from));
                            let v: [f64; 3] = std::array::from_fn(|k| {
                                structure.positions[j][k] + s[k] - structure.positions[i][k]
                            });
                            if norm(v) < cutoff {
                                found.push((i, j, shift));
                            }
                        }
                    }
                }
            }
        }
        found.sort();
        found
    }

    fn listed(
        structure: &Structure,
        cutoff: f64,
    ) -> Result<Vec<(usize, usize, [i32; 3])>, NeighbourError> {
        let pairs = neighbour_pairs(structure, cutoff)?;
        for p in &pairs {
            assert!((norm(p.vector) - p.distance).abs() < 1e-12);
        }
        let mut found: Vec<_> = pairs.iter().map(|p| (p.i, p.j, p.shift)).collect();
        found.sort();
        Ok(found)
    }

    #[test]
    fn small_skewed_periodic_cell_with_large_cutoff() -> Result<(), NeighbourError> {
        let cell = Cell::new([[2.5, 0.0, 0.0], [1.9, 2.2, 0.0], [0.4, -0.3, 2.8]]);
        let s = Structure::new(
            vec![29, 29, 29],
            vec![[0.1, 0.2, 0.3], [1.4, 1.1, 0.9], [-3.0, 5.0, 7.5]],
        )
        .with_cell(cell, [true, true, true]);
        assert_eq!(listed(&s, 5.3)?, brute_force(&s, 5.3, 6));
        Ok(())
    }

    #[test]
    fn slab_periodic_in_two_axes() -> Result<(), NeighbourError> {
        let cell = Cell::new([[5.8, 0.0, 0.0], [2.9, 5.0, 0.0], [0.0, 0.0, 20.0]]);
        let positions: Vec<[f64; 3]> = (0..12)
            .map(|i| {
                [
                    0.7 * i as f64,
                    0.37 * (i * i % 7) as f64,
                    1.9 * (i % 4) as f64 + 3.0,
                ]
            })
            .collect();
        let s = Structure::new(vec![47; 12], positions).with_cell(cell, [true, true, false]);
        assert_eq!(listed(&s, 6.0)?, brute_force(&s, 6.0, 4));
        Ok(())
    }

    /// Fuzz finding (xyz target): an atom 4.6e9 cells outside a slab's cell
    /// overflowed the i32 lattice shifts (a panic with overflow checks, wrong
    /// pairs without). Such an atom is refused; one 10⁶ cells out still gives
    /// the pairs of its wrapped copy.
    #[test]
    fn an_atom_too_many_cells_outside_is_refused() -> Result<(), NeighbourError> {
        let cell = Cell::new([[0.784, 0.0, 0.0], [3.89, 5.01, 0.0], [0.0, 0.0, 31.1]]);
        let slab = |x: f64| {
            Structure::new(
                vec![47, 47, 6],
                vec![[0.0, 0.0, 12.0], [x, 0.0, 12.0], [0.02, 0.08, 21.7]],
            )
            .with_cell(cell, [true, true, false])
        };
        match neighbour_pairs(&slab(3590438193.0), 3.0) {
            Err(NeighbourError::FarOutside { index, axis, cells }) => {
                assert_eq!((index, axis), (1, 0));
                assert!(cells > MAX_CELLS_OUTSIDE, "{cells}");
            }
            other => panic!("expected FarOutside, got {other:?}"),
        }
        for x in [-3590438193.0, 1e300] {
            assert!(matches!(
                neighbour_pairs(&slab(x), 3.0),
                Err(NeighbourError::FarOutside { index: 1, .. })
            ));
        }
        let distances = |x: f64| -> Result<Vec<f64>, NeighbourError> {
            let mut d: Vec<f64> = neighbour_pairs(&slab(x), 3.0)?
                .iter()
                .map(|p| p.distance)
                .collect();
            d.sort_by(f64::total_cmp);
            Ok(d)
        };
        let (near, far) = (distances(0.3)?, distances(0.784 * 1e6 + 0.3)?);
        assert!(!near.is_empty());
        assert_eq!(near.len(), far.len());
        for (a, b) in near.iter().zip(&far) {
            assert!((a - b).abs() < 1e-6, "{a} {b}");
        }
        Ok(())
    }

    #[test]
    fn gas_phase_without_cell() -> Result<(), NeighbourError> {
        let positions: Vec<[f64; 3]> = (0..30)
            .map(|i| {
                [
                    (i as f64 * 1.37).sin() * 4.0,
                    (i as f64 * 0.71).cos() * 3.0,
                    i as f64 * 0.4,
                ]
            })
            .collect();
        let s = Structure::new(vec![6; 30], positions);
        assert_eq!(listed(&s, 2.0)?, brute_force(&s, 2.0, 0));
        Ok(())
    }
}
