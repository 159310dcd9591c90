"""Check `curvhop energy --potential xtb:…` against the xtb program on fresh molecules.

Usage (needs RDKit and ASE, and curvhop built, e.g. `cargo build -p curvhop-cli`):

    python xtask/peers/check_xtb.py [--curvhop PATH] [--seed N] [SMILES ...]

Each SMILES (a default set when none is given) is embedded with RDKit's
ETKDG (random seed N, not optimized, so forces are far from zero), written as
extended XYZ, and computed twice per method: by `curvhop energy FILE
--potential xtb:gfnff|xtb:gfn2 --json` and by `xtb FILE.xyz --gfnff|--gfn 2
--grad`, each in a fresh directory. Prints |ΔE| (Hartree) and the largest
|ΔF| component (Hartree/Bohr) per molecule and method, and exits 1 if any
exceeds 1e-6.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import ase
import ase.io
import ase.units
from rdkit import Chem
from rdkit.Chem import AllChem

DEFAULT = {
    "phenol": "Oc1ccccc1",
    "acetic acid": "CC(=O)O",
    "urea": "NC(N)=O",
    "morpholine": "C1COCCN1",
    "toluene": "Cc1ccccc1",
    "nitromethane": "C[N+](=O)[O-]",
    "alanine": "CC(N)C(=O)O",
    "furfural": "O=Cc1ccco1",
}
METHODS = [("xtb:gfnff", ["--gfnff"]), ("xtb:gfn2", ["--gfn", "2"])]


def embed(smiles, seed):
    molecule = Chem.AddHs(Chem.MolFromSmiles(smiles))
    parameters = AllChem.ETKDGv3()
    parameters.randomSeed = seed
    if AllChem.EmbedMolecule(molecule, parameters) != 0:
        raise RuntimeError(f"RDKit could not embed {smiles}")
    return ase.Atoms(
        [atom.GetSymbol() for atom in molecule.GetAtoms()],
        positions=molecule.GetConformer().GetPositions(),
    )


def program(atoms, flags):
    with tempfile.TemporaryDirectory(prefix="check-xtb-") as directory:
        ase.io.write(os.path.join(directory, "input.xyz"), atoms, format="xyz")
        subprocess.run(
            ["xtb", "input.xyz", *flags, "--grad"],
            cwd=directory,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        with open(os.path.join(directory, "energy")) as handle:
            energy = float(handle.read().split("\n")[1].split()[1])
        n = len(atoms)
        with open(os.path.join(directory, "gradient")) as handle:
            lines = handle.read().split("\n")[2 + n : 2 + 2 * n]
        gradient = [[float(x.replace("D", "E")) for x in line.split()] for line in lines]
    return energy, gradient


def curvhop(binary, atoms, spec):
    with tempfile.TemporaryDirectory(prefix="check-curvhop-") as directory:
        path = os.path.join(directory, "input.extxyz")
        ase.io.write(path, atoms, format="extxyz")
        output = subprocess.run(
            [binary, "energy", path, "--potential", spec, "--json"],
            cwd=directory,
            check=True,
            capture_output=True,
            text=True,
        )
    result = json.loads(output.stdout)
    energy = result["energy"] / ase.units.Hartree
    gradient = [
        [-f * ase.units.Bohr / ase.units.Hartree for f in force] for force in result["forces"]
    ]
    return energy, gradient


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--curvhop", default="target/debug/curvhop")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("smiles", nargs="*")
    arguments = parser.parse_args()
    binary = os.path.abspath(arguments.curvhop)
    molecules = {s: s for s in arguments.smiles} if arguments.smiles else DEFAULT
    worst = 0.0
    print(f"{'molecule':<14} {'atoms':>5} {'method':<10} {'E / Eh':>16} {'|dE| / Eh':>10} {'max|dF| / Eh/Bohr':>18}")
    for name, smiles in molecules.items():
        atoms = embed(smiles, arguments.seed)
        for spec, flags in METHODS:
            ours_energy, ours_gradient = curvhop(binary, atoms, spec)
            energy, gradient = program(atoms, flags)
            d_energy = abs(ours_energy - energy)
            d_force = max(
                abs(a - b)
                for ours_row, row in zip(ours_gradient, gradient)
                for a, b in zip(ours_row, row)
            )
            worst = max(worst, d_energy, d_force)
            print(f"{name:<14} {len(atoms):>5} {spec:<10} {energy:>16.10f} {d_energy:>10.1e} {d_force:>18.1e}")
    print(f"largest difference: {worst:.1e}")
    sys.exit(0 if worst < 1e-6 else 1)


if __name__ == "__main__":
    main()
