"""Check `curvhop energy --potential emt` against ASE's EMT on fresh configurations.

Builds structures with ASE that are not in tests/data (other metals, random
alloys, adsorbates, clusters, bulk fcc in small triclinic cells, wires,
rattled and strained copies, atoms outside the cell), writes each as extended
XYZ, reads it back with ASE (so both codes see the same rounded positions),
computes ASE's EMT energy and forces, runs the curvhop binary on the file and
compares. Prints the worst deviations per category and exits non-zero if any
case misses 1e-6 eV in energy or 1e-5 eV/Å in a force component.

    python xtask/peers/check_emt.py [--curvhop target/release/curvhop] [--seed 7] [--keep DIR]

A development check, not part of `cargo test` (which must not need Python).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from ase import Atoms
from ase.build import add_adsorbate, bulk, fcc100, fcc110, fcc111, molecule
from ase.calculators.emt import EMT
from ase.cluster import Decahedron, Icosahedron, Octahedron
from ase.io import read, write

METALS = ["Al", "Cu", "Ag", "Au", "Ni", "Pd", "Pt"]
LIGHT = ["H", "C", "N", "O"]
ENERGY_TOLERANCE = 1e-6
FORCE_TOLERANCE = 1e-5


def rattled(atoms, rng, amplitude):
    atoms = atoms.copy()
    atoms.positions += rng.normal(scale=amplitude, size=atoms.positions.shape)
    return atoms


def strained(atoms, rng, amount):
    atoms = atoms.copy()
    deformation = np.eye(3) + rng.uniform(-amount, amount, size=(3, 3))
    atoms.set_cell(atoms.cell[:] @ deformation, scale_atoms=True)
    return atoms


def random_alloy(atoms, rng, elements):
    atoms = atoms.copy()
    atoms.set_chemical_symbols(list(rng.choice(elements, size=len(atoms))))
    return atoms


def cases(rng):
    """(category, name, Atoms) for every configuration to check."""
    out = []
    for metal in METALS:
        # One-atom primitive fcc cell: rhombohedral (triclinic), every
        # neighbour is a periodic image of the atom itself.
        primitive = bulk(metal, "fcc")
        out.append(("bulk primitive triclinic", f"{metal} primitive", primitive))
        out.append(("bulk primitive triclinic", f"{metal} primitive strained",
                    strained(primitive, rng, 0.06)))
        cubic = bulk(metal, "fcc", cubic=True).repeat((2, 2, 2))
        out.append(("bulk rattled", f"{metal}32 rattled", rattled(cubic, rng, 0.08)))
    for k in range(4):
        cell = bulk("Cu", "fcc", a=3.75, cubic=True).repeat((2, 2, 2))
        alloy = random_alloy(rattled(strained(cell, rng, 0.03), rng, 0.07), rng, METALS)
        out.append(("alloy bulk", f"alloy bulk {k}", alloy))
    small = bulk("Ag", "fcc", a=4.09).repeat((2, 1, 1))
    out.append(("alloy bulk", "AgAu triclinic 2-atom",
                random_alloy(strained(small, rng, 0.05), rng, ["Ag", "Au"])))
    for builder, metal, adsorbate, site in [
        (fcc111, "Pt", "O", "fcc"),
        (fcc111, "Pd", "H", "hcp"),
        (fcc100, "Ni", "C", "hollow"),
        (fcc110, "Cu", "N", "longbridge"),
        (fcc111, "Al", "O", "ontop"),
        (fcc100, "Au", "H", "bridge"),
    ]:
        slab = builder(metal, size=(2, 2, 4), vacuum=7.0)
        add_adsorbate(slab, adsorbate, 1.4, site)
        out.append(("slab + adsorbate", f"{adsorbate} on {metal}({builder.__name__[3:]})",
                    rattled(slab, rng, 0.05)))
    for name, metal, height in [("CO", "Cu", 1.9), ("CH3OH", "Ag", 2.3), ("NH3", "Pt", 2.1),
                                ("H2O", "Pd", 2.2)]:
        slab = fcc111(metal, size=(3, 3, 3), vacuum=8.0)
        add_adsorbate(slab, molecule(name), height, "ontop")
        out.append(("slab + molecule", f"{name} on {metal}(111)", rattled(slab, rng, 0.03)))
    alloy_slab = random_alloy(fcc111("Pd", size=(3, 3, 4), vacuum=6.0), rng, ["Pd", "Pt", "Ni"])
    out.append(("slab + adsorbate", "PdPtNi(111) alloy slab", rattled(alloy_slab, rng, 0.05)))
    for name, cluster in [
        ("Ag55 icosahedron", Icosahedron("Ag", noshells=3)),
        ("Cu13 icosahedron", Icosahedron("Cu", noshells=2)),
        ("Pt38 truncated octahedron", Octahedron("Pt", length=4, cutoff=1)),
        ("Au decahedron", Decahedron("Au", p=3, q=1, r=0)),
        ("Ni19 octahedron", Octahedron("Ni", length=3)),
    ]:
        out.append(("cluster", name, rattled(cluster, rng, 0.05)))
        out.append(("cluster", name + " alloy", random_alloy(rattled(cluster, rng, 0.08), rng, METALS)))
    cluster = Icosahedron("Pd", noshells=2)
    cluster.extend(Atoms("OH", positions=[[0, 0, 4.7], [0, 0.8, 5.3]]))
    out.append(("cluster", "Pd13 + OH", rattled(cluster, rng, 0.05)))
    wire = bulk("Au", "fcc", a=4.08, cubic=True).repeat((3, 1, 1))
    wire.pbc = [True, False, False]
    out.append(("wire (pbc T F F)", "Au wire", rattled(wire, rng, 0.06)))
    outside = rattled(bulk("Ni", "fcc", cubic=True).repeat((2, 2, 1)), rng, 0.05)
    outside.positions += [7.3, -11.1, 4.4]  # far outside the cell: wrapping must not matter
    out.append(("bulk rattled", "Ni16 outside its cell", outside))
    light = Atoms("CHNO", positions=[[0, 0, 0], [1.1, 0, 0], [0, 1.4, 0], [0, 0, 1.3]])
    out.append(("cluster", "CHNO molecule", rattled(light, rng, 0.05)))
    return out


def run_curvhop(binary, path):
    result = subprocess.run([binary, "energy", path, "--potential", "emt", "--json"],
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"curvhop failed on {path}: {result.stderr.strip()}")
    return json.loads(result.stdout)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    parser.add_argument("--curvhop", default=os.path.join(root, "target", "release", "curvhop"))
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--keep", help="write the structures into this directory and keep them")
    args = parser.parse_args()
    if not os.path.exists(args.curvhop):
        sys.exit(f"{args.curvhop} not found: build it with `cargo build --release -p curvhop-cli`")
    rng = np.random.default_rng(args.seed)
    directory = args.keep or tempfile.mkdtemp(prefix="curvhop-check-emt-")
    os.makedirs(directory, exist_ok=True)
    worst = {}
    failures = 0
    total = 0
    for index, (category, name, atoms) in enumerate(cases(rng)):
        path = os.path.join(directory, f"case{index:03d}.extxyz")
        atoms.info.pop("adsorbate_info", None)  # a dict extxyz cannot store
        write(path, atoms, format="extxyz")
        atoms = read(path)  # both codes see the same (rounded) positions
        atoms.calc = EMT()
        energy = atoms.get_potential_energy()
        forces = atoms.get_forces()
        ours = run_curvhop(args.curvhop, path)
        de = abs(ours["energy"] - energy)
        df = float(np.max(np.abs(np.array(ours["forces"]) - forces))) if len(atoms) else 0.0
        ok = de < ENERGY_TOLERANCE and df < FORCE_TOLERANCE
        failures += not ok
        total += 1
        w = worst.setdefault(category, [0.0, 0.0, 0])
        w[0], w[1], w[2] = max(w[0], de), max(w[1], df), w[2] + 1
        print(f"{'ok  ' if ok else 'FAIL'} {name:34s} {len(atoms):4d} atoms  "
              f"E = {energy:14.8f} eV  |dE| = {de:.1e}  max|dF| = {df:.1e}")
    print("\nworst deviations per category")
    print("| category | cases | max abs dE (eV) | max abs dF (eV/Å) |")
    print("| --- | ---: | ---: | ---: |")
    for category, (de, df, count) in worst.items():
        print(f"| {category} | {count} | {de:.1e} | {df:.1e} |")
    all_de = max(w[0] for w in worst.values())
    all_df = max(w[1] for w in worst.values())
    print(f"| all | {total} | {all_de:.1e} | {all_df:.1e} |")
    if not args.keep:
        for entry in os.listdir(directory):
            os.remove(os.path.join(directory, entry))
        os.rmdir(directory)
    if failures:
        sys.exit(f"{failures} of {total} cases outside 1e-6 eV / 1e-5 eV/Å")


if __name__ == "__main__":
    main()
