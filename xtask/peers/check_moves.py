"""Every seed gives a move at the paper's large step widths (issue 9, "must show").

For molecules that are not in tests/data, RDKit embeds and MMFF-relaxes a
conformer (explicit hydrogens); the script runs

    curvhop move FILE --coords dic --fraction 0.25 --constrain stretches
                 --step-width DR --seed S --out OUT --json

for every seed and step width and checks, independently of curvhop's own
connectivity, that each RDKit bond keeps its length to 1e-3 Å in the
written structure. A seed without a move (any non-zero exit) is a failure.
It prints, per molecule and step width, the seeds that moved, how many
needed a redraw, how many were shortened, the largest bond drift and the
median largest Cartesian component.

Run by hand (needs rdkit and numpy in the Python):
    cargo build --release -p curvhop-cli
    python xtask/peers/check_moves.py target/release/curvhop [--seeds 20]
Exits non-zero on any failure.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from molecules import conformer, write_extxyz  # noqa: E402

MOLECULES = {
    "ibuprofen": "CC(C)Cc1ccc(cc1)C(C)C(=O)O",
    "caffeine": "Cn1cnc2c1c(=O)n(C)c(=O)n2C",
    "aspirin": "CC(=O)Oc1ccccc1C(=O)O",
    "hexanoic acid": "CCCCCC(=O)O",
}
STEP_WIDTHS = (1.5, 2.0, 2.5)
BOND_TOLERANCE = 1e-3


def read_positions(path):
    with open(path) as handle:
        lines = handle.read().splitlines()
    n = int(lines[0])
    return np.array([[float(x) for x in line.split()[1:4]] for line in lines[2 : 2 + n]])


def lengths(positions, bonds):
    return np.array([np.linalg.norm(positions[i] - positions[j]) for i, j in bonds])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("curvhop")
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    failures = []
    with tempfile.TemporaryDirectory() as scratch:
        for name, smiles in MOLECULES.items():
            symbols, positions, bonds = conformer(smiles, seed=7)
            path = os.path.join(scratch, name.replace(" ", "_") + ".extxyz")
            write_extxyz(path, symbols, positions)
            start = lengths(read_positions(path), bonds)
            out = os.path.join(scratch, "moved.extxyz")
            for dr in STEP_WIDTHS:
                moved = redrawn = shortened = 0
                drift = 0.0
                largest = []
                for seed in range(args.seeds):
                    result = subprocess.run(
                        [args.curvhop, "move", path, "--coords", "dic", "--fraction", "0.25",
                         "--constrain", "stretches", "--step-width", str(dr),
                         "--seed", str(seed), "--out", out, "--json"],
                        capture_output=True, text=True,
                    )
                    if result.returncode != 0:
                        failures.append(f"{name} dr {dr} seed {seed}: {result.stderr.strip()}")
                        continue
                    report = json.loads(result.stdout)
                    moved += 1
                    redrawn += report["draws"] > 1
                    shortened += report["shortened"] is not None
                    largest.append(report["largest_component"])
                    d = float(np.max(np.abs(lengths(read_positions(out), bonds) - start)))
                    drift = max(drift, d)
                    if d > BOND_TOLERANCE:
                        failures.append(f"{name} dr {dr} seed {seed}: a bond moved by {d:.2e} Å")
                median = float(np.median(largest)) if largest else float("nan")
                print(
                    f"{name:14s} N={len(symbols):3d} dr {dr}: moved {moved}/{args.seeds}, "
                    f"redrawn {redrawn}, shortened {shortened}, largest bond drift "
                    f"{drift:.1e} Å, median largest component {median:.2f} Å"
                )
    for failure in failures:
        print("FAIL", failure)
    print(f"{len(failures)} failures")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
