"""Independent check of curvhop's DICs, CDICs, constraints and trial moves on
molecules that are not in tests/data (issue 3, "must show").

For each SMILES, RDKit embeds and MMFF-relaxes a conformer (explicit
hydrogens); the script writes it as extended XYZ and runs the program:

- `curvhop coords FILE --json`: `dic.count` must be 3N − 6 (3N − 5 for the
  linear molecules), and with `--constrain stretches` exactly the number of
  RDKit's bonds fewer;
- `curvhop move FILE --coords dic --constrain stretches --step-width DR
  --seed S` for several seeds and step widths: every RDKit bond length of
  the written structure within 1e-4 Å of the start, and the largest
  Cartesian component of the move (reported, compared with DR). A move
  that the program reports as unrealizable (exit 1, "cannot be realized")
  is counted, not failed; anything else is a failure.

Then the adsorbates of tests/data: CH4 on Ag(111) and β-acid on Au(111)
with `--subsystem tag:0` — 3 translations, 3 rotations and 3 Nₐ
coordinates of the adsorbate over the fixed slab (for CH4/Ag the free
silver atoms are fixed with `--constrain atoms:element:Ag`), constrained
CDIC moves that keep every bond and never move a fixed atom (compared
exactly, as floats read back from the files).

Run by hand (needs rdkit and numpy in the Python):
    cargo build --release -p curvhop-cli
    python xtask/peers/check_dic.py target/release/curvhop
Prints one line per case and exits non-zero on any failure.
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import molecules  # noqa: E402
from molecules import write_extxyz  # noqa: E402

MOLECULES = {
    "ethanol": ("CCO", False),
    "glycine": ("NCC(=O)O", False),
    "icosane": ("C" * 20, False),
    "caffeine": ("Cn1cnc2c1c(=O)n(C)c(=O)n2C", False),
    "aspirin": ("CC(=O)Oc1ccccc1C(=O)O", False),
    "acetonitrile": ("CC#N", False),
    "HCN": ("C#N", True),
    "CO2": ("O=C=O", True),
    "acetylene": ("C#C", True),
}
STEP_WIDTHS = (0.5, 1.0, 1.5)
SEEDS = range(8)
BOND_TOLERANCE = 1e-4

failures = []


def conformer(smiles):
    return molecules.conformer(smiles, seed=11)


def read_extxyz(path):
    """Symbols, positions and the move mask (True = may move) of the first frame."""
    with open(path) as handle:
        lines = handle.read().splitlines()
    n = int(lines[0])
    header = lines[1]
    properties = header.split("Properties=")[1].split()[0].split(":")
    names = properties[0::3]
    counts = [int(c) for c in properties[2::3]]
    columns = {}
    k = 0
    for name, count in zip(names, counts):
        columns[name] = (k, count)
        k += count
    rows = [line.split() for line in lines[2 : 2 + n]]
    p0, _ = columns["pos"]
    positions = np.array([[float(x) for x in r[p0 : p0 + 3]] for r in rows])
    if "move_mask" in columns:
        m0, _ = columns["move_mask"]
        mask = [r[m0] in ("T", "True") for r in rows]
    else:
        mask = [True] * n
    return [r[0] for r in rows], positions, mask


def run(curvhop, *args):
    return subprocess.run([curvhop, *args], capture_output=True, text=True)


def coords(curvhop, path, *extra):
    result = run(curvhop, "coords", path, "--json", *extra)
    if result.returncode != 0:
        raise RuntimeError(f"coords {path} {extra}: {result.stderr.strip()}")
    return json.loads(result.stdout)


def check(condition, message):
    if not condition:
        failures.append(message)
    return condition


def moves(curvhop, path, start, bonds, extra, label):
    """Constrained moves over seeds and step widths: bond drift, largest components, counts."""
    drift = 0.0
    largest = {dr: [] for dr in STEP_WIDTHS}
    unrealizable = 0
    fixed_moved = 0
    with tempfile.TemporaryDirectory() as scratch:
        out = os.path.join(scratch, "moved.extxyz")
        for dr in STEP_WIDTHS:
            for seed in SEEDS:
                result = run(
                    curvhop, "move", path, *extra, "--constrain", "stretches",
                    "--step-width", str(dr), "--seed", str(seed), "--out", out, "--json",
                )
                if result.returncode != 0:
                    if "cannot be realized" in result.stderr:
                        unrealizable += 1
                        continue
                    check(False, f"{label}: move dr {dr} seed {seed}: {result.stderr.strip()}")
                    continue
                report = json.loads(result.stdout)
                largest[dr].append(report["largest_component"])
                _, moved, _ = read_extxyz(out)
                _, _, mask = read_extxyz(path)
                for i, j in bonds:
                    before = np.linalg.norm(start[j] - start[i])
                    after = np.linalg.norm(moved[j] - moved[i])
                    drift = max(drift, abs(after - before))
                for i, free in enumerate(mask):
                    if not free and not np.array_equal(moved[i], start[i]):
                        fixed_moved += 1
    check(drift < BOND_TOLERANCE, f"{label}: a bond drifted by {drift:.2e} Å")
    check(fixed_moved == 0, f"{label}: {fixed_moved} fixed-atom positions changed")
    total = len(STEP_WIDTHS) * len(SEEDS)
    check(unrealizable < total, f"{label}: no move realizable")
    summary = ", ".join(
        f"dr {dr}: median {np.median(v):.2f} [{min(v):.2f}–{max(v):.2f}]" if v else f"dr {dr}: –"
        for dr, v in largest.items()
    )
    return (
        f"{total - unrealizable}/{total} moves realized, bond drift {drift:.1e} Å, "
        f"fixed atoms moved {fixed_moved}; largest component {summary}"
    )


def main():
    curvhop = os.path.abspath(sys.argv[1])
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with tempfile.TemporaryDirectory() as scratch:
        for name, (smiles, linear) in MOLECULES.items():
            symbols, positions, bonds = conformer(smiles)
            path = os.path.join(scratch, f"{name}.extxyz")
            write_extxyz(path, symbols, positions)
            _, start, _ = read_extxyz(path)
            n = len(symbols)
            expected = 3 * n - (5 if linear else 6)
            plain = coords(curvhop, path)
            held = coords(curvhop, path, "--constrain", "stretches")
            ok = check(plain["dic"]["count"] == expected, f"{name}: {plain['dic']['count']} DICs, expected {expected}")
            ok &= check(
                held["dic"]["count"] == expected - len(bonds),
                f"{name}: {held['dic']['count']} constrained DICs, expected {expected - len(bonds)}",
            )
            ok &= check(plain["bonds"] == bonds, f"{name}: bonds differ from RDKit's")
            line = moves(curvhop, path, start, bonds, ["--coords", "dic"], name)
            print(
                f"{name:13s} N={n:3d} DICs {plain['dic']['count']:3d} (3N-{5 if linear else 6}) "
                f"bonds {len(bonds):2d} constrained {held['dic']['count']:3d} "
                f"{'ok' if ok else 'FAIL'}; {line}"
            )

        for file, extra in [
            ("ch4_ag111_2x2x4.extxyz", ["--constrain", "atoms:element:Ag"]),
            ("beta_acid_au111_5x5x6.extxyz", []),
        ]:
            path = os.path.join(root, "tests", "data", file)
            symbols, start, mask = read_extxyz(path)
            document = coords(curvhop, path, "--subsystem", "tag:0", *extra)
            c = document["coordinates"]
            adsorbate = [i for i, s in enumerate(symbols) if s not in ("Ag", "Au")]
            na = len(adsorbate)
            ok = check(
                (c["translations"], c["rotations"], c["internal"], c["cartesian"], c["count"])
                == (3, 3, 3 * na - 6, 0, 3 * na),
                f"{file}: coordinates {c}",
            )
            bonds = [b for b in document["bonds"] if b[0] in adsorbate and b[1] in adsorbate]
            line = moves(
                curvhop, path, start, bonds,
                ["--coords", "cdic", "--subsystem", "tag:0", *extra], file,
            )
            print(
                f"{file}: Nₐ={na} translations {c['translations']} rotations {c['rotations']} "
                f"internal {c['internal']} cartesian {c['cartesian']} count {c['count']} = 3Nₐ "
                f"(constrained {c['constrained']}) {'ok' if ok else 'FAIL'}; {line}"
            )

    if failures:
        print("\nFAILURES:")
        for f in failures:
            print("  " + f)
        sys.exit(1)
    print("\nall checks passed")


if __name__ == "__main__":
    main()
