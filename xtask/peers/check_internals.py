"""Independent check of `curvhop coords` on molecules that are not in tests/data.

For each SMILES, RDKit embeds and MMFF-relaxes a conformer (with explicit
hydrogens); the script writes it as extended XYZ, runs
`curvhop coords FILE --json` and checks

- the bonds equal RDKit's bond list (as sorted 0-based pairs), and
- every primitive value agrees with a separate geometry code: ASE's
  get_distance / get_angle / get_dihedral for stretches, bends and torsions,
  numpy for out-of-plane angles (Wilson's definition) and linear bends (the
  definition in crates/internals/src/primitives.rs, re-implemented here).

Each molecule is checked twice: as relaxed, and rattled (Gaussian, σ = 0.04 Å,
seeded) so that values away from equilibrium — linear bends that are not 0,
slightly non-planar centres — are compared too.

Run by hand (needs rdkit, ase and numpy in the Python):
    cargo build --release -p curvhop-cli
    python xtask/peers/check_internals.py target/release/curvhop
Prints one line per molecule and exits non-zero on any disagreement.
"""
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
from ase import Atoms
from ase.io import read, write
from rdkit import Chem
from rdkit.Chem import AllChem

TOLERANCE = 1e-7

MOLECULES = {
    "ethanol": "CCO",
    "acetic acid": "CC(=O)O",
    "pyridine": "c1ccncc1",
    "caffeine": "Cn1cnc2c1c(=O)n(C)c(=O)n2C",
    "icosane": "C" * 20,
    "acetonitrile": "CC#N",
    "2-butyne": "CC#CC",
    "benzonitrile": "N#Cc1ccccc1",
    "aspirin": "CC(=O)Oc1ccccc1C(=O)O",
    "glycine": "NCC(=O)O",
    "cyclopropane": "C1CC1",
    "nitromethane": "C[N+](=O)[O-]",
}


def conformer(smiles):
    mol = Chem.AddHs(Chem.MolFromSmiles(smiles))
    params = AllChem.ETKDGv3()
    params.randomSeed = 7
    if AllChem.EmbedMolecule(mol, params) != 0:
        raise RuntimeError(f"RDKit could not embed {smiles}")
    AllChem.MMFFOptimizeMolecule(mol, maxIters=2000)
    positions = mol.GetConformer().GetPositions()
    symbols = [a.GetSymbol() for a in mol.GetAtoms()]
    bonds = sorted(
        sorted((b.GetBeginAtomIdx(), b.GetEndAtomIdx())) for b in mol.GetBonds()
    )
    return Atoms(symbols, positions=positions), [list(b) for b in bonds]


def unit(v):
    return v / np.linalg.norm(v)


def out_of_plane(p, out, centre, p1, p2):
    n = unit(np.cross(p[p1] - p[centre], p[p2] - p[centre]))
    return math.asin(float(np.dot(n, unit(p[out] - p[centre]))))


def linear_bend(p, primitive):
    a, b, c = primitive["atoms"][:3]
    e = unit(p[c] - p[a])
    if "reference" in primitive:
        ref = np.array(primitive["reference"], dtype=float)
    else:
        ref = p[primitive["atoms"][3]] - p[b]
    w = unit(ref - np.dot(ref, e) * e)
    if primitive["axis"] == 1:
        w = np.cross(e, w)
    u = p[a] - p[b]
    v = p[c] - p[b]
    return math.atan2(np.dot(u, w), -np.dot(u, e)) + math.atan2(np.dot(v, w), np.dot(v, e))


def reference_value(atoms, primitive):
    kind = primitive["kind"]
    idx = primitive["atoms"]
    p = atoms.get_positions()
    if kind == "stretch":
        return atoms.get_distance(*idx)
    if kind == "bend":
        return math.radians(atoms.get_angle(*idx))
    if kind == "torsion":
        return math.radians(atoms.get_dihedral(*idx))
    if kind == "out_of_plane":
        return out_of_plane(p, *idx)
    if kind == "linear_bend":
        return linear_bend(p, primitive)
    raise ValueError(f"unknown kind {kind}")


def difference(kind, a, b):
    d = a - b
    if kind == "torsion":
        d = (d + math.pi) % (2 * math.pi) - math.pi
    return abs(d)


def main():
    curvhop = sys.argv[1]
    failures = 0
    overall = {}
    with tempfile.TemporaryDirectory() as tmp:
        rng = np.random.default_rng(2016)
        cases = []
        for name, smiles in MOLECULES.items():
            atoms, bonds = conformer(smiles)
            cases.append((name, smiles, atoms, bonds))
            rattled = atoms.copy()
            rattled.positions += rng.normal(0.0, 0.04, size=rattled.positions.shape)
            cases.append((name + " (rattled)", smiles, rattled, bonds))
        for name, smiles, atoms, bonds in cases:
            path = os.path.join(tmp, name.replace(" ", "_").replace("(", "").replace(")", "") + ".extxyz")
            write(path, atoms, format="extxyz")
            # Read back what the file holds, so both codes see the same numbers.
            atoms = read(path)
            out = subprocess.run(
                [curvhop, "coords", path, "--json"], capture_output=True, text=True
            )
            if out.returncode != 0:
                print(f"{name}: curvhop failed: {out.stderr.strip()}")
                failures += 1
                continue
            doc = json.loads(out.stdout)
            same_bonds = doc["bonds"] == bonds
            worst = {}
            for primitive in doc["primitives"]:
                kind = primitive["kind"]
                d = difference(kind, primitive["value"], reference_value(atoms, primitive))
                worst[kind] = max(worst.get(kind, 0.0), d)
                overall[kind] = max(overall.get(kind, 0.0), d)
            ok = same_bonds and all(d <= TOLERANCE for d in worst.values())
            failures += not ok
            counts = {}
            for primitive in doc["primitives"]:
                counts[primitive["kind"]] = counts.get(primitive["kind"], 0) + 1
            detail = ", ".join(
                f"{k} {counts[k]} (max |Δ| {worst[k]:.1e})" for k in sorted(counts)
            )
            print(
                f"{'ok  ' if ok else 'FAIL'} {name} ({smiles}): {len(atoms)} atoms, "
                f"bonds {'equal RDKit' if same_bonds else 'DIFFER from RDKit'} "
                f"({len(bonds)}); {detail}"
            )
            if not same_bonds:
                print(f"     curvhop {doc['bonds']}\n     rdkit   {bonds}")
    print(
        "overall max |Δ| by kind: "
        + ", ".join(f"{k} {v:.2e}" for k, v in sorted(overall.items()))
    )
    print(f"{failures} failure(s), tolerance {TOLERANCE:g}")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
