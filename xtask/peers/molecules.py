"""RDKit conformers of molecules given as SMILES, for the peer checks."""
from rdkit import Chem
from rdkit.Chem import AllChem


def conformer(smiles, seed):
    """Symbols, positions (Å) and sorted bonds of an ETKDG + MMFF94 conformer with hydrogens."""
    mol = Chem.AddHs(Chem.MolFromSmiles(smiles))
    params = AllChem.ETKDGv3()
    params.randomSeed = seed
    if AllChem.EmbedMolecule(mol, params) != 0:
        raise RuntimeError(f"RDKit could not embed {smiles}")
    AllChem.MMFFOptimizeMolecule(mol, maxIters=5000)
    positions = mol.GetConformer().GetPositions()
    symbols = [a.GetSymbol() for a in mol.GetAtoms()]
    bonds = sorted(sorted((b.GetBeginAtomIdx(), b.GetEndAtomIdx())) for b in mol.GetBonds())
    return symbols, positions, bonds


def write_extxyz(path, symbols, positions):
    """A gas-phase extended XYZ file of one frame."""
    with open(path, "w") as handle:
        handle.write(f"{len(symbols)}\nProperties=species:S:1:pos:R:3 pbc=\"F F F\"\n")
        for s, p in zip(symbols, positions):
            handle.write(f"{s} {p[0]:.10f} {p[1]:.10f} {p[2]:.10f}\n")
