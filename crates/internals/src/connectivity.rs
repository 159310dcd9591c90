//! Bonds from covalent radii, fragments, and auxiliary bonds that join fragments.

use atoms::{Pair, Structure, neighbour_pairs};

use crate::error::InternalsError;
use crate::geometry::{Shift, Site, neg_shift};
use crate::options::Options;
use crate::primitives::COINCIDENT_DISTANCE;

/// A bond between atom `i` and image `shift` of atom `j`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bond {
    /// First atom (global index), `i ≤ j`.
    pub i: usize,
    /// Second atom (global index).
    pub j: usize,
    /// Lattice shift of atom j's image: the bond vector is r_j + shift·cell − r_i
    /// with positions as stored when the bond was found.
    pub shift: Shift,
    /// Length in Å when the bond was found.
    pub length: f64,
    /// `true` for a bond added only to join fragments (not a covalent bond).
    pub auxiliary: bool,
}

impl Bond {
    /// The two ends as sites, atom i unshifted.
    pub fn sites(&self) -> (Site, Site) {
        (Site::atom(self.i), Site::image(self.j, self.shift))
    }
}

/// The bond graph of a structure (or of a subset of its atoms).
#[derive(Clone, Debug, PartialEq)]
pub struct Connectivity {
    n_atoms: usize,
    atoms: Vec<usize>,
    bonds: Vec<Bond>,
    fragments: Vec<Vec<usize>>,
    neighbours: Vec<Vec<Site>>,
}

/// Union-find over local indices, for fragments.
struct Components {
    parent: Vec<usize>,
    count: usize,
}

impl Components {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
            count: n,
        }
    }

    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    /// Merge the components of a and b; `true` if they were different.
    fn union(&mut self, a: usize, b: usize) -> bool {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return false;
        }
        let (low, high) = if ra < rb { (ra, rb) } else { (rb, ra) };
        self.parent[high] = low;
        self.count -= 1;
        true
    }
}

impl Connectivity {
    /// Bond every pair of atoms closer than r_cov(i) + r_cov(j) +
    /// `options.bond_tolerance` (minimum image under periodic boundaries,
    /// found by a cell list in O(N)), find the fragments, and — with
    /// `options.join_fragments` — join them through their closest atom pairs
    /// by auxiliary bonds (Kruskal over inter-fragment pairs).
    pub fn build(structure: &Structure, options: &Options) -> Result<Self, InternalsError> {
        structure.validate()?;
        options.validate()?;
        let n_atoms = structure.len();
        let atoms: Vec<usize> = match &options.atoms {
            None => (0..n_atoms).collect(),
            Some(list) => {
                if let Some(&index) = list.iter().find(|&&a| a >= n_atoms) {
                    return Err(InternalsError::AtomIndex { index, n_atoms });
                }
                let mut list = list.clone();
                list.sort_unstable();
                list.dedup();
                list
            }
        };
        // Neighbour search over the selected atoms only, so a molecule on a
        // large slab costs what the molecule costs. Local index → global atoms[local].
        let subset;
        let target = if atoms.len() == n_atoms {
            structure
        } else {
            let mut s = Structure::new(
                atoms.iter().map(|&a| structure.numbers[a]).collect(),
                atoms.iter().map(|&a| structure.positions[a]).collect(),
            );
            s.cell = structure.cell;
            s.pbc = structure.pbc;
            subset = s;
            &subset
        };
        let radii: Vec<f64> = atoms
            .iter()
            .map(|&a| structure.element(a).covalent_radius)
            .collect();
        let largest = radii.iter().copied().fold(0.0, f64::max);
        let cutoff = 2.0 * largest + options.bond_tolerance;

        let mut bonds = Vec::new();
        let mut components = Components::new(atoms.len());
        if cutoff > 0.0 && !atoms.is_empty() {
            for pair in neighbour_pairs(target, cutoff)? {
                if pair.distance < COINCIDENT_DISTANCE {
                    return Err(InternalsError::CoincidentAtoms {
                        first: atoms[pair.i],
                        second: atoms[pair.j],
                        distance: pair.distance,
                    });
                }
                if pair.distance < radii[pair.i] + radii[pair.j] + options.bond_tolerance {
                    bonds.push(bond_of(&pair, &atoms, false));
                    components.union(pair.i, pair.j);
                }
            }
        }
        let fragments = fragments_of(&mut components, &atoms);
        sort_bonds(&mut bonds);

        if options.join_fragments && components.count > 1 {
            let mut auxiliary = join(target, &atoms, &mut components, cutoff)?;
            sort_bonds(&mut auxiliary);
            bonds.extend(auxiliary);
        }

        let mut neighbours = vec![Vec::new(); n_atoms];
        for bond in &bonds {
            neighbours[bond.i].push(Site::image(bond.j, bond.shift));
            neighbours[bond.j].push(Site::image(bond.i, neg_shift(bond.shift)));
        }
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        Ok(Self {
            n_atoms,
            atoms,
            bonds,
            fragments,
            neighbours,
        })
    }

    /// Number of atoms of the structure (all of them, not only the selected).
    pub fn n_atoms(&self) -> usize {
        self.n_atoms
    }

    /// The selected atoms, ascending (every atom without a selection).
    pub fn atoms(&self) -> &[usize] {
        &self.atoms
    }

    /// Every bond: covalent ones sorted by (i, j, shift), then auxiliary ones.
    pub fn bonds(&self) -> &[Bond] {
        &self.bonds
    }

    /// Covalent bonds as atom pairs \[i, j\], i < j, sorted, each pair once
    /// (images and bonds of an atom to its own image left out).
    pub fn bond_pairs(&self) -> Vec<[usize; 2]> {
        self.pairs(false)
    }

    /// Auxiliary bonds that join fragments, as atom pairs like [`Connectivity::bond_pairs`].
    pub fn auxiliary_pairs(&self) -> Vec<[usize; 2]> {
        self.pairs(true)
    }

    fn pairs(&self, auxiliary: bool) -> Vec<[usize; 2]> {
        let mut pairs: Vec<[usize; 2]> = self
            .bonds
            .iter()
            .filter(|b| b.auxiliary == auxiliary && b.i != b.j)
            .map(|b| [b.i, b.j])
            .collect();
        pairs.sort_unstable();
        pairs.dedup();
        pairs
    }

    /// Connected components over covalent bonds: each sorted, ordered by their first atom.
    pub fn fragments(&self) -> &[Vec<usize>] {
        &self.fragments
    }

    /// The sites bonded to `atom` (covalent and auxiliary), as seen from
    /// `atom` unshifted; empty for atoms outside the selection.
    pub fn neighbours(&self, atom: usize) -> &[Site] {
        self.neighbours.get(atom).map_or(&[], Vec::as_slice)
    }
}

fn bond_of(pair: &Pair, atoms: &[usize], auxiliary: bool) -> Bond {
    Bond {
        i: atoms[pair.i],
        j: atoms[pair.j],
        shift: pair.shift,
        length: pair.distance,
        auxiliary,
    }
}

fn sort_bonds(bonds: &mut [Bond]) {
    bonds.sort_by_key(|b| (b.i, b.j, b.shift));
}

fn fragments_of(components: &mut Components, atoms: &[usize]) -> Vec<Vec<usize>> {
    let mut by_root: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for (local, &atom) in atoms.iter().enumerate() {
        by_root
            .entry(components.find(local))
            .or_default()
            .push(atom);
    }
    // Roots are the smallest local index of each component and atoms are
    // ascending, so fragments come out ordered by their first atom.
    by_root.into_values().collect()
}

/// Auxiliary bonds joining all components: pairs within a growing radius,
/// shortest first, each kept when it connects two components. Over all
/// rounds this is Kruskal's algorithm on the inter-fragment pairs.
fn join(
    target: &Structure,
    atoms: &[usize],
    components: &mut Components,
    bond_cutoff: f64,
) -> Result<Vec<Bond>, InternalsError> {
    let mut radius = (1.5 * bond_cutoff).max(2.0);
    // Every pair is within reach once the radius exceeds the extent of the
    // atoms plus the periodic cell vectors; beyond that nothing can change.
    let mut low = [f64::INFINITY; 3];
    let mut high = [f64::NEG_INFINITY; 3];
    for p in &target.positions {
        for k in 0..3 {
            low[k] = low[k].min(p[k]);
            high[k] = high[k].max(p[k]);
        }
    }
    let mut reach = atoms::vector::norm(std::array::from_fn(|k| high[k] - low[k]));
    if let Some(cell) = &target.cell {
        for k in 0..3 {
            if target.pbc[k] {
                reach += atoms::vector::norm(cell.vectors()[k]);
            }
        }
    }
    let mut auxiliary = Vec::new();
    loop {
        let mut candidates: Vec<Pair> = neighbour_pairs(target, radius)?
            .into_iter()
            .filter(|p| components.find(p.i) != components.find(p.j))
            .collect();
        candidates.sort_by(|a, b| {
            a.distance
                .total_cmp(&b.distance)
                .then((a.i, a.j, a.shift).cmp(&(b.i, b.j, b.shift)))
        });
        for pair in &candidates {
            if components.union(pair.i, pair.j) {
                auxiliary.push(bond_of(pair, atoms, true));
            }
        }
        if components.count <= 1 {
            return Ok(auxiliary);
        }
        if radius > 2.0 * reach + 1.0 {
            // Unreachable for finite positions: every pair is in the list by now.
            return Err(InternalsError::JoinFailed {
                fragments: components.count,
            });
        }
        radius *= 2.0;
    }
}
