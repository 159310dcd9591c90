"""Independent count of the distinct minima a curvhop search stored (issue 9,
"must show": the reported `unique_intact_minima` against an independent count).

Every intact minimum in RUN_DIR/minima.extxyz is re-relaxed to fmax 1e-4 eV/Å
by the program itself,

    curvhop relax MIN --config CONFIG --reference START --fmax 1e-4 --steps 20000 --out OUT --json

(the search's `[potential]` table; `--reference` builds the model from the
search's start, as `curvhop search` does: the valence model takes its reference
lengths and angles from that structure; atoms fixed in the start stay fixed),
and the re-relaxed structures are clustered without curvhop's comparer:

- molecules (no periodic axes): every atom, hydrogens included, an RDKit
  molecule from the XYZ block with `rdDetermineBonds.DetermineConnectivity`; two minima are one
  when their energies agree within 5 meV and `rdMolAlign.GetBestRMS` (RMSD
  under the graph's automorphisms after the best rigid superposition) is at
  most 0.125 Å for the structure or its mirror image (curvhop counts mirror
  images as one by default);
- adsorbates (periodic slab): the site class of the adsorbate's carbon —
  top, bridge, fcc or hcp: the nearest of the top layer's atoms, the
  midpoints of its nearest-neighbour pairs and the centres of its
  nearest-neighbour triangles (hcp when an atom of the second layer lies
  below the centre, fcc otherwise), laterally, minimum image — and energies
  within 2 meV.

Clustering is by leaders, lowest energy first: each minimum joins the first
cluster whose lowest member it matches. Prints the stored, independent and
reported counts and whether they agree within max(2, 25 %); exits 1 when not.

The stored minima are one representative per merged group, so this recount
cannot see minima merged that are distinct. For that, rerun the search with
a strict comparer (`[duplicates] rmsd_tolerance = 1e-6`, `position_tolerance
= 1e-6`, `energy_tolerance = 1e-9`): walkers move to the trial's own
structure, never to a stored one, so the run makes the same steps and stores
every relaxation; the recount of that run is the number of distinct minima
the original run visited.

    cargo build --release -p curvhop-cli
    target/peers-venv/bin/python xtask/peers/check_minima.py \
        target/release/curvhop RUN_DIR CONFIG.toml
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import tomllib

import numpy as np
from rdkit import Chem, RDLogger
from rdkit.Chem import rdDetermineBonds, rdMolAlign

RDLogger.DisableLog("rdApp.*")

MOLECULAR = {1, 5, 6, 7, 8, 9, 14, 15, 16, 17, 33, 34, 35, 52, 53}
SYMBOLS = {1: "H", 6: "C", 7: "N", 8: "O", 47: "Ag", 78: "Pt", 79: "Au", 18: "Ar"}


def parse_extxyz(path):
    """Frames of an extended XYZ file: dicts with symbols, positions, info, cell, pbc."""
    frames = []
    with open(path) as f:
        lines = f.read().splitlines()
    i = 0
    while i < len(lines):
        if not lines[i].strip():
            i += 1
            continue
        n = int(lines[i])
        comment = lines[i + 1]
        info = parse_comment(comment)
        props = info.get("Properties", "species:S:1:pos:R:3").split(":")
        columns = []
        for k in range(0, len(props), 3):
            columns.append((props[k], props[k + 1], int(props[k + 2])))
        symbols, positions, fixed, tags = [], [], [], []
        for line in lines[i + 2 : i + 2 + n]:
            words = line.split()
            at = 0
            for name, kind, count in columns:
                values = words[at : at + count]
                at += count
                if name == "species":
                    symbols.append(values[0])
                elif name == "pos":
                    positions.append([float(v) for v in values])
                elif name == "move_mask":
                    fixed.append(values[0] in ("F", "False", "0"))
                elif name == "tags":
                    tags.append(int(values[0]))
        cell = None
        if "Lattice" in info:
            cell = np.array([float(v) for v in info["Lattice"].split()]).reshape(3, 3)
        pbc = [w == "T" for w in info.get("pbc", "F F F").split()]
        frames.append(
            {
                "symbols": symbols,
                "positions": np.array(positions),
                "fixed": fixed or [False] * n,
                "tags": tags or [0] * n,
                "info": info,
                "cell": cell,
                "pbc": pbc,
            }
        )
        i += 2 + n
    return frames


def parse_comment(comment):
    """key=value pairs of an extended XYZ comment line (values may be quoted)."""
    info = {}
    i = 0
    while i < len(comment):
        while i < len(comment) and comment[i] == " ":
            i += 1
        start = i
        while i < len(comment) and comment[i] not in "= ":
            i += 1
        key = comment[start:i]
        if not key:
            break
        if i < len(comment) and comment[i] == "=":
            i += 1
            if i < len(comment) and comment[i] == '"':
                end = comment.index('"', i + 1)
                info[key] = comment[i + 1 : end]
                i = end + 1
            else:
                start = i
                while i < len(comment) and comment[i] != " ":
                    i += 1
                info[key] = comment[start:i]
        else:
            info[key] = "T"
    return info


def write_extxyz(path, frame):
    """One frame with the start's move_mask and tags, so fixed atoms stay fixed."""
    n = len(frame["symbols"])
    header = 'Properties=species:S:1:pos:R:3:move_mask:L:1:tags:I:1'
    if frame["cell"] is not None:
        header = 'Lattice="' + " ".join(f"{x:.10f}" for x in frame["cell"].ravel()) + '" ' + header
    header += ' pbc="' + " ".join("T" if p else "F" for p in frame["pbc"]) + '"'
    with open(path, "w") as f:
        f.write(f"{n}\n{header}\n")
        for s, p, fixed, tag in zip(frame["symbols"], frame["positions"], frame["fixed"], frame["tags"]):
            f.write(f"{s} {p[0]:.12f} {p[1]:.12f} {p[2]:.12f} {'F' if fixed else 'T'} {tag}\n")


def atomic_number(symbol):
    return Chem.GetPeriodicTable().GetAtomicNumber(symbol)


def rerelax(curvhop, config, start, frame, workdir, index):
    source = os.path.join(workdir, f"min{index}.extxyz")
    out = os.path.join(workdir, f"min{index}-relaxed.extxyz")
    write_extxyz(source, frame)
    result = subprocess.run(
        [curvhop, "relax", source, "--config", config, "--reference", start,
         "--fmax", "1e-4", "--steps", "20000", "--out", out, "--json"],
        capture_output=True, text=True,
    )
    if result.returncode != 0:
        raise RuntimeError(f"curvhop relax of minimum {index}: {result.stderr.strip()}")
    report = json.loads(result.stdout)
    relaxed = parse_extxyz(out)[0]
    relaxed["energy"] = report["energy"]
    relaxed["converged"] = report["converged"]
    relaxed["fixed"] = frame["fixed"]
    relaxed["tags"] = frame["tags"]
    return relaxed


def molecule(frame):
    symbols = frame["symbols"]
    positions = frame["positions"]
    block = f"{len(symbols)}\n\n" + "".join(
        f"{s} {p[0]:.10f} {p[1]:.10f} {p[2]:.10f}\n" for s, p in zip(symbols, positions)
    )
    mol = Chem.MolFromXYZBlock(block)
    rdDetermineBonds.DetermineConnectivity(mol)
    return mol


def mirrored(mol):
    copy = Chem.Mol(mol)
    conf = copy.GetConformer()
    for i in range(copy.GetNumAtoms()):
        p = conf.GetAtomPosition(i)
        conf.SetAtomPosition(i, (-p.x, p.y, p.z))
    return copy


def same_conformer(a, b, mirror):
    rms = rdMolAlign.GetBestRMS(Chem.Mol(b), a)
    if mirror:
        rms = min(rms, rdMolAlign.GetBestRMS(mirrored(b), a))
    return rms


def minimum_image_2d(d, cell):
    """Lateral minimum image of displacement d over the first two lattice vectors."""
    a, b = cell[0][:2], cell[1][:2]
    m = np.array([a, b]).T
    f = np.linalg.solve(m, d[:2])
    best = None
    for i in (-1, 0, 1):
        for j in (-1, 0, 1):
            g = f - np.round(f) + np.array([i, j])
            v = m @ g
            if best is None or np.linalg.norm(v) < np.linalg.norm(best):
                best = v
    return best


def lateral_images(d, cell, cutoff):
    """Every lateral periodic image of displacement d shorter than cutoff (Å)."""
    m = np.array([cell[0][:2], cell[1][:2]]).T
    f = np.linalg.solve(m, d[:2])
    f = f - np.round(f)
    images = []
    for i in (-2, -1, 0, 1, 2):
        for j in (-2, -1, 0, 1, 2):
            v = m @ (f + np.array([i, j]))
            if np.linalg.norm(v) < cutoff:
                images.append(v)
    return images


def site_class(frame):
    """top, bridge, fcc or hcp for the adsorbate's carbon (the first heavy molecular atom)."""
    numbers = [atomic_number(s) for s in frame["symbols"]]
    positions = frame["positions"]
    cell = frame["cell"]
    substrate = [i for i, z in enumerate(numbers) if z not in MOLECULAR]
    heavy = [i for i, z in enumerate(numbers) if z in MOLECULAR and z != 1]
    carbon = heavy[0]
    z = positions[substrate, 2]
    top_z = z.max()
    top = [i for i in substrate if positions[i, 2] > top_z - 0.5]
    below = [i for i in substrate if top_z - 0.5 - 2.0 < positions[i, 2] <= top_z - 0.5]
    second_z = max(positions[i, 2] for i in below)
    second = [i for i in below if positions[i, 2] > second_z - 0.5]
    # Nearest-neighbour vectors in the top layer: every lateral image (a small
    # cell holds several images of one neighbour at the same distance).
    nn = min(
        np.linalg.norm(minimum_image_2d(positions[b] - positions[a], cell))
        for a in top for b in top if a < b
    )
    neighbour_vectors = {a: [] for a in top}
    sites = [("top", positions[a][:2]) for a in top]
    for a in top:
        for b in top:
            for d in lateral_images(positions[b] - positions[a], cell, 1.1 * nn):
                if np.linalg.norm(d) < 1e-6:
                    continue
                neighbour_vectors[a].append(d)
                sites.append(("bridge", positions[a][:2] + d / 2))
    for a in top:
        vectors = neighbour_vectors[a]
        for u in vectors:
            for v in vectors:
                if np.linalg.norm(u - v) < 1.1 * nn and u[0] * v[1] - u[1] * v[0] > 0:
                    centre = positions[a][:2] + (u + v) / 3
                    under = min(
                        np.linalg.norm(minimum_image_2d(np.append(centre - positions[s][:2], 0), cell))
                        for s in second
                    )
                    sites.append(("hcp" if under < 0.3 * nn else "fcc", centre))
    c = positions[carbon][:2]
    best = min(sites, key=lambda s: np.linalg.norm(minimum_image_2d(np.append(c - s[1], 0), cell)))
    distance = np.linalg.norm(minimum_image_2d(np.append(c - best[1], 0), cell))
    return best[0], distance


def leaders(items, same):
    """Leader clustering, lowest energy first: the number of clusters and their sizes."""
    order = sorted(range(len(items)), key=lambda i: items[i]["energy"])
    clusters = []
    for i in order:
        for cluster in clusters:
            if same(items[cluster[0]], items[i]):
                cluster.append(i)
                break
        else:
            clusters.append([i])
    return clusters


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("curvhop")
    parser.add_argument("run_dir")
    parser.add_argument("config")
    parser.add_argument("--energy-tolerance", type=float, default=None,
                        help="eV (default 5e-3 for molecules, 2e-3 for adsorbates)")
    parser.add_argument("--rmsd", type=float, default=0.125, help="Å, molecules")
    args = parser.parse_args()

    with open(args.config, "rb") as f:
        config = tomllib.load(f)
    start = os.path.join(os.path.dirname(os.path.abspath(args.config)), config["structure"])
    reference = parse_extxyz(start)[0]
    mirror = config.get("duplicates", {}).get("mirror_images", True)
    with open(os.path.join(args.run_dir, "summary.json")) as f:
        summary = json.load(f)
    frames = parse_extxyz(os.path.join(args.run_dir, "minima.extxyz"))
    intact = [fr for fr in frames if fr["info"].get("intact") == "T"]
    for fr in intact:
        fr["fixed"] = reference["fixed"]
        fr["tags"] = reference["tags"]
        if fr["cell"] is None:
            fr["cell"] = reference["cell"]
    periodic = any(reference["pbc"])

    with tempfile.TemporaryDirectory() as workdir:
        relaxed = [rerelax(args.curvhop, args.config, start, fr, workdir, k) for k, fr in enumerate(intact)]
    unconverged = sum(1 for r in relaxed if not r["converged"])
    shifts = [float(np.abs(r["energy"] - float(fr["info"]["energy"]))) for r, fr in zip(relaxed, intact)]

    if periodic:
        tolerance = args.energy_tolerance if args.energy_tolerance is not None else 2e-3
        for r in relaxed:
            r["site"], r["site_distance"] = site_class(r)
        clusters = leaders(relaxed, lambda a, b: a["site"] == b["site"]
                           and abs(a["energy"] - b["energy"]) <= tolerance)
        described = [
            f"{relaxed[c[0]]['site']} E={relaxed[c[0]]['energy']:.5f} ×{len(c)}" for c in clusters
        ]
        criterion = f"site class of C and energy within {tolerance * 1e3:g} meV"
    else:
        tolerance = args.energy_tolerance if args.energy_tolerance is not None else 5e-3
        for r in relaxed:
            r["mol"] = molecule(r)
        clusters = leaders(relaxed, lambda a, b: abs(a["energy"] - b["energy"]) <= tolerance
                           and same_conformer(a["mol"], b["mol"], mirror) <= args.rmsd)
        described = [f"E={relaxed[c[0]]['energy']:.5f} ×{len(c)}" for c in clusters]
        criterion = (f"all-atom GetBestRMS ≤ {args.rmsd} Å{' (or mirror image)' if mirror else ''}"
                     f" and energy within {tolerance * 1e3:g} meV")

    reported = summary["unique_intact_minima"]
    independent = len(clusters)
    agree = abs(reported - independent) <= max(2, 0.25 * independent)
    print(f"{args.run_dir}: {len(intact)} stored intact minima re-relaxed to fmax 1e-4 "
          f"({unconverged} not converged; largest energy change {max(shifts, default=0):.2e} eV)")
    print(f"  clustered by {criterion}: {independent} independent")
    for d in described:
        print(f"    {d}")
    print(f"  reported unique_intact_minima {reported}, revisits_of_start {summary['revisits_of_start']}")
    print(f"  agree within max(2, 25 %): {'yes' if agree else 'no'}")
    print(json.dumps({"stored_intact": len(intact), "independent": independent,
                      "reported": reported, "agree": agree}))
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
