//! Adsorption sites of a close-packed surface: top, bridge, fcc and hcp
//! hollow positions in the primitive surface cell, found from the slab.
//!
//! The slab's top layer is the substrate atoms within 0.5 Å of the highest
//! one (along z, the normal of an ASE slab); the primitive lattice is
//! spanned by the two shortest top-layer neighbour vectors 60° apart; a
//! hollow is hcp when an atom of the second layer lies under it, fcc
//! otherwise. Positions are folded into the primitive cell with a top-layer
//! atom at its origin.

use atoms::Structure;
use serde::{Deserialize, Serialize};

/// A high-symmetry adsorption site.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SiteKind {
    /// Above a top-layer atom.
    Top,
    /// Between two neighbouring top-layer atoms.
    Bridge,
    /// Hollow with no atom below in the second layer.
    Fcc,
    /// Hollow above a second-layer atom.
    Hcp,
}

impl SiteKind {
    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            SiteKind::Top => "top",
            SiteKind::Bridge => "bridge",
            SiteKind::Fcc => "fcc",
            SiteKind::Hcp => "hcp",
        }
    }
}

/// Why sites cannot be found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SitesError {
    /// Not a slab periodic along a and b only.
    #[error("adsorption sites need a slab periodic along a and b (pbc T T F)")]
    NotASlab,
    /// Too few substrate atoms to find a lattice.
    #[error("the top layer has no two atoms to span a surface lattice")]
    NoLattice,
}

/// The sites of one primitive surface cell.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceSites {
    /// Primitive in-plane lattice vectors (x, y in Å), 60° apart.
    pub primitive: [[f64; 2]; 2],
    /// A top-layer atom's lateral position: the cell's origin (Å).
    pub origin: [f64; 2],
    /// Every site of the primitive cell, lateral positions relative to the origin (Å).
    pub sites: Vec<(SiteKind, [f64; 2])>,
}

fn layer(structure: &Structure, atoms: &[usize], below: f64) -> Vec<usize> {
    let top = atoms
        .iter()
        .map(|&i| structure.positions[i][2])
        .filter(|&z| z < below)
        .fold(f64::NEG_INFINITY, f64::max);
    atoms
        .iter()
        .copied()
        .filter(|&i| (structure.positions[i][2] - top).abs() < 0.5)
        .collect()
}

impl SurfaceSites {
    /// The sites of `slab`, whose substrate is every atom not in `molecule_atoms`.
    pub fn detect(slab: &Structure, molecule_atoms: &[usize]) -> Result<Self, SitesError> {
        if slab.pbc != [true, true, false] {
            return Err(SitesError::NotASlab);
        }
        let lattice = slab.lattice().ok().flatten().ok_or(SitesError::NotASlab)?;
        let substrate: Vec<usize> = (0..slab.len())
            .filter(|i| molecule_atoms.binary_search(i).is_err())
            .collect();
        let top = layer(slab, &substrate, f64::INFINITY);
        let top_z = top
            .iter()
            .map(|&i| slab.positions[i][2])
            .fold(f64::INFINITY, f64::min);
        let second = layer(slab, &substrate, top_z - 0.5);
        let &first = top.first().ok_or(SitesError::NoLattice)?;
        let origin = slab.positions[first];
        // Neighbour vectors to every top-layer atom, minimum image.
        let mut vectors: Vec<[f64; 2]> = top
            .iter()
            .filter(|&&j| j != first)
            .map(|&j| {
                let d = lattice
                    .minimum_image(atoms::vector::sub(slab.positions[j], origin))
                    .0;
                [d[0], d[1]]
            })
            .collect();
        // Periodic images of the origin itself are lattice vectors too (1×1 cells).
        for v in lattice.periodic_vectors() {
            vectors.push([v[0], v[1]]);
        }
        let length = |v: &[f64; 2]| (v[0] * v[0] + v[1] * v[1]).sqrt();
        vectors.retain(|v| length(v) > 0.5);
        vectors.sort_by(|a, b| length(a).total_cmp(&length(b)));
        let v1 = *vectors.first().ok_or(SitesError::NoLattice)?;
        let shortest = length(&v1);
        let v2 = vectors
            .iter()
            .filter(|v| (length(v) - shortest).abs() < 0.1 * shortest)
            .find(|v| {
                let cos = (v[0] * v1[0] + v[1] * v1[1]) / (length(v) * shortest);
                (cos - 0.5).abs() < 0.05
            })
            .copied()
            .ok_or(SitesError::NoLattice)?;
        let at = |a: f64, b: f64| [a * v1[0] + b * v2[0], a * v1[1] + b * v2[1]];
        let mut sites = vec![
            (SiteKind::Top, at(0.0, 0.0)),
            (SiteKind::Bridge, at(0.5, 0.0)),
            (SiteKind::Bridge, at(0.0, 0.5)),
            (SiteKind::Bridge, at(0.5, 0.5)),
        ];
        let mut result = Self {
            primitive: [v1, v2],
            origin: [origin[0], origin[1]],
            sites: Vec::new(),
        };
        for f in [1.0 / 3.0, 2.0 / 3.0] {
            let hollow = at(f, f);
            let covered = second.iter().any(|&i| {
                let p = slab.positions[i];
                let folded = result.fold([p[0], p[1]]);
                result.distance(folded, hollow) < 0.5
            });
            sites.push((
                if covered {
                    SiteKind::Hcp
                } else {
                    SiteKind::Fcc
                },
                hollow,
            ));
        }
        result.sites = sites;
        Ok(result)
    }

    /// Fractional coordinates of lateral position `p` (Å) in the primitive cell, in [0, 1).
    pub fn fractional(&self, p: [f64; 2]) -> [f64; 2] {
        let [a, b] = self.primitive;
        let d = [p[0] - self.origin[0], p[1] - self.origin[1]];
        let det = a[0] * b[1] - a[1] * b[0];
        let u = (d[0] * b[1] - d[1] * b[0]) / det;
        let v = (a[0] * d[1] - a[1] * d[0]) / det;
        [u - u.floor(), v - v.floor()]
    }

    /// Lateral position `p` (Å) folded into the primitive cell, relative to the origin.
    pub fn fold(&self, p: [f64; 2]) -> [f64; 2] {
        let [u, v] = self.fractional(p);
        let [a, b] = self.primitive;
        [u * a[0] + v * b[0], u * a[1] + v * b[1]]
    }

    /// Shortest distance (Å) between two folded positions over primitive translations.
    pub fn distance(&self, p: [f64; 2], q: [f64; 2]) -> f64 {
        let [a, b] = self.primitive;
        let mut best = f64::INFINITY;
        for i in -1..=1 {
            for j in -1..=1 {
                let x = p[0] - q[0] + i as f64 * a[0] + j as f64 * b[0];
                let y = p[1] - q[1] + i as f64 * a[1] + j as f64 * b[1];
                best = best.min((x * x + y * y).sqrt());
            }
        }
        best
    }

    /// The site nearest to the folded position `p`, and its distance (Å).
    pub fn nearest(&self, p: [f64; 2]) -> (SiteKind, f64) {
        self.sites
            .iter()
            .map(|&(kind, s)| (kind, self.distance(p, s)))
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap_or((SiteKind::Top, f64::INFINITY))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::methane_on_silver;

    #[test]
    fn ag111_sites_are_found_and_classified() -> Result<(), SitesError> {
        let slab = methane_on_silver();
        let molecule: Vec<usize> = (16..21).collect();
        let sites = SurfaceSites::detect(&slab, &molecule)?;
        let nn = 2.892_066_735_052_98;
        for v in sites.primitive {
            assert!(((v[0] * v[0] + v[1] * v[1]).sqrt() - nn).abs() < 1e-6);
        }
        // The carbon sits on a top site.
        let c = slab.positions[16];
        assert_eq!(sites.nearest(sites.fold([c[0], c[1]])).0, SiteKind::Top);
        // Second-layer atoms (tag 2) are under the hcp hollows, third-layer (tag 3) under fcc.
        for (tag, kind) in [(2, SiteKind::Hcp), (3, SiteKind::Fcc)] {
            let i = (0..slab.len()).find(|&i| slab.tags[i] == tag).unwrap_or(0);
            let p = slab.positions[i];
            let (found, distance) = sites.nearest(sites.fold([p[0], p[1]]));
            assert_eq!(found, kind, "tag {tag}");
            assert!(distance < 1e-6);
        }
        // Half-way between two top atoms is a bridge.
        let a = slab.positions[12];
        let b = slab.positions[13];
        let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
        assert_eq!(sites.nearest(sites.fold(mid)).0, SiteKind::Bridge);
        assert_eq!(
            SurfaceSites::detect(&atoms::Structure::new(vec![1], vec![[0.0; 3]]), &[]),
            Err(SitesError::NotASlab)
        );
        Ok(())
    }
}
