//! Every constant of the valence force field, with its source.
//!
//! * UFF atom types: Rappé, Casewit, Colwell, Goddard & Skiff, J. Am. Chem.
//!   Soc. 114, 10024 (1992), Table 1 — valence radius r, natural angle θ,
//!   van der Waals distance x and well depth D, effective charge Z, sp3 and
//!   sp2 torsional barriers V and U, GMP electronegativity χ. The numbers are
//!   those of the paper as distributed with RDKit's UFF (`Params.cpp`), which
//!   reproduces Table 1.
//! * UFF formulas and their constants (same paper): bond-order correction
//!   λ = 0.1332, force-constant prefactor 664.12 kcal mol⁻¹ Å e⁻², torsion
//!   rules (n, φ₀, V), inversion constants (6 and 50 kcal/mol).
//! * Bond dissociation energies: average bond enthalpies (kJ/mol) as printed
//!   in general-chemistry tables (e.g. Brown, LeMay & Bursten, *Chemistry:
//!   The Central Science*, Table 8.4); C=O is the carbonyl value, not CO₂'s.
//!   Pairs missing from the table fall back on UFF's 70 kcal/mol per unit
//!   bond order.
//! * Geometric thresholds that are curvhop's own choices, not UFF's (when a
//!   centre counts as linear or planar, where torsions fade near 180°), are
//!   marked "curvhop's threshold"; the bond-breaking window and the van der
//!   Waals cutoff are options ([`super::ValenceOptions`]).
//! * Units: 1 kcal/mol = 0.043 364 1 eV and 1 kJ/mol = 0.010 364 27 eV
//!   (ASE's `units.kcal / units.mol`, `units.kJ / units.mol`).

/// One kcal/mol in eV (ASE: `units.kcal / units.mol`).
pub const KCAL_PER_MOL: f64 = 0.043_364_103_900_593_22;

/// One kJ/mol in eV (ASE: `units.kJ / units.mol`).
pub const KJ_PER_MOL: f64 = 0.010_364_269_574_711_572;

/// UFF's bond-order correction constant λ in r_BO = −λ (r_i + r_j) ln n (Rappé 1992, eq. 3).
pub const UFF_LAMBDA: f64 = 0.1332;

/// UFF's force-constant prefactor in kcal mol⁻¹ Å e⁻² (k_ij = 664.12 Z_i Z_j / r³, Rappé 1992, eq. 6).
pub const UFF_FORCE_PREFACTOR: f64 = 664.12;

/// UFF's bond dissociation energy per unit bond order in kcal/mol, used for pairs without a tabulated bond enthalpy.
pub const UFF_BOND_ENERGY_PER_ORDER: f64 = 70.0;

/// UFF inversion force constant for sp2 carbon and nitrogen centres, kcal/mol (Rappé 1992).
pub const UFF_INVERSION_SP2: f64 = 6.0;

/// UFF inversion force constant for an sp2 carbon bonded to a carbonyl oxygen, kcal/mol (Rappé 1992).
pub const UFF_INVERSION_CARBONYL: f64 = 50.0;

/// UFF sp3–sp2 torsion barrier (n = 6), kcal/mol (Rappé 1992).
pub const UFF_TORSION_SP3_SP2: f64 = 1.0;

/// UFF barrier for an sp3–sp2 torsion whose sp2 atom has another sp2 neighbour (propene-like, n = 3), kcal/mol.
pub const UFF_TORSION_SP3_SP2_CONJUGATED: f64 = 2.0;

/// UFF's sp2–sp2 torsion prefactor: V = 5 √(U_j U_k) (1 + 4.18 ln n), kcal/mol (Rappé 1992, eq. 17).
pub const UFF_SP2_TORSION_PREFACTOR: f64 = 5.0;

/// UFF's bond-order coefficient in the sp2–sp2 torsion barrier (the 4.18 above).
pub const UFF_SP2_TORSION_BOND_ORDER: f64 = 4.18;

/// Reference angles above this (degrees) get UFF's linear bend K (1 + cos θ) (curvhop's threshold).
pub const LINEAR_BEND_DEGREES: f64 = 170.0;

/// Two-coordinate C or N with a reference angle above this (degrees) is sp, C_1/N_1 (curvhop's threshold).
pub const LINEAR_CENTRE_DEGREES: f64 = 165.0;

/// Three-coordinate N whose reference bond angles sum to at least this (degrees) is planar, N_R (curvhop's threshold).
pub const PLANAR_NITROGEN_DEGREES: f64 = 350.0;

/// Torsion and inversion terms start to fade as one of their bond angles opens past this (degrees) …
pub const LINEARITY_START_DEGREES: f64 = 160.0;

/// … and are gone at this angle (degrees), before dihedral and out-of-plane angles become undefined at 180°.
pub const LINEARITY_END_DEGREES: f64 = 175.0;

/// UFF sp3 torsion barrier V for group-16 pairs (O–O 2.0, S and heavier 6.8 kcal/mol), used with n = 2, φ₀ = 90°.
pub fn uff_group16_barrier(number: u8) -> f64 {
    if number == 8 { 2.0 } else { 6.8 }
}

/// A UFF atom type: Table 1 of Rappé et al. (1992).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UffType {
    /// The UFF label, e.g. `"C_3"`.
    pub label: &'static str,
    /// Atomic number.
    pub number: u8,
    /// Valence bond radius r_i in Å.
    pub radius: f64,
    /// Natural valence angle θ_i in degrees (informative: bends use the reference angles).
    pub angle: f64,
    /// Van der Waals minimum distance x_i in Å.
    pub vdw_distance: f64,
    /// Van der Waals well depth D_i in kcal/mol.
    pub vdw_depth: f64,
    /// Effective charge Z_i in e.
    pub effective_charge: f64,
    /// sp3 torsional barrier V_i in kcal/mol.
    pub sp3_torsion: f64,
    /// sp2 torsional constant U_i in kcal/mol.
    pub sp2_torsion: f64,
    /// GMP electronegativity χ_i in eV.
    pub electronegativity: f64,
}

// One row of Rappé et al.'s Table 1, in the table's column order: the rows
// below read like the paper, which an options struct would not.
#[expect(
    clippy::too_many_arguments,
    reason = "a table row in the paper's column order"
)]
const fn uff(
    label: &'static str,
    number: u8,
    radius: f64,
    angle: f64,
    vdw_distance: f64,
    vdw_depth: f64,
    effective_charge: f64,
    sp3_torsion: f64,
    sp2_torsion: f64,
    electronegativity: f64,
) -> UffType {
    UffType {
        label,
        number,
        radius,
        angle,
        vdw_distance,
        vdw_depth,
        effective_charge,
        sp3_torsion,
        sp2_torsion,
        electronegativity,
    }
}

/// The UFF atom types the valence model assigns (Rappé 1992, Table 1).
///
/// Columns: label, Z, r (Å), θ (deg), x (Å), D (kcal/mol), Z* (e), V, U (kcal/mol), χ (eV).
pub const UFF_TYPES: [UffType; 22] = [
    uff("H_", 1, 0.354, 180.0, 2.886, 0.044, 0.712, 0.0, 0.0, 4.528),
    uff(
        "C_3", 6, 0.757, 109.47, 3.851, 0.105, 1.912, 2.119, 2.0, 5.343,
    ),
    uff("C_2", 6, 0.732, 120.0, 3.851, 0.105, 1.912, 0.0, 2.0, 5.343),
    uff("C_1", 6, 0.706, 180.0, 3.851, 0.105, 1.912, 0.0, 2.0, 5.343),
    uff(
        "N_3", 7, 0.700, 106.7, 3.660, 0.069, 2.544, 0.450, 2.0, 6.899,
    ),
    uff("N_R", 7, 0.699, 120.0, 3.660, 0.069, 2.544, 0.0, 2.0, 6.899),
    uff("N_2", 7, 0.685, 111.2, 3.660, 0.069, 2.544, 0.0, 2.0, 6.899),
    uff("N_1", 7, 0.656, 180.0, 3.660, 0.069, 2.544, 0.0, 2.0, 6.899),
    uff(
        "O_3", 8, 0.658, 104.51, 3.500, 0.060, 2.300, 0.018, 2.0, 8.741,
    ),
    uff("O_2", 8, 0.634, 120.0, 3.500, 0.060, 2.300, 0.0, 2.0, 8.741),
    uff("O_1", 8, 0.639, 180.0, 3.500, 0.060, 2.300, 0.0, 2.0, 8.741),
    uff("F_", 9, 0.668, 180.0, 3.364, 0.050, 1.735, 0.0, 2.0, 10.874),
    uff(
        "Si3", 14, 1.117, 109.47, 4.295, 0.402, 2.323, 1.225, 1.25, 4.168,
    ),
    uff(
        "P_3+3", 15, 1.101, 93.8, 4.147, 0.305, 2.863, 2.400, 1.25, 5.463,
    ),
    uff(
        "P_3+5", 15, 1.056, 109.47, 4.147, 0.305, 2.863, 2.400, 1.25, 5.463,
    ),
    uff(
        "S_3+2", 16, 1.064, 92.1, 4.035, 0.274, 2.703, 0.484, 1.25, 6.928,
    ),
    uff(
        "S_3+4", 16, 1.049, 103.2, 4.035, 0.274, 2.703, 0.484, 1.25, 6.928,
    ),
    uff(
        "S_3+6", 16, 1.027, 109.47, 4.035, 0.274, 2.703, 0.484, 1.25, 6.928,
    ),
    uff(
        "S_2", 16, 0.854, 120.0, 4.035, 0.274, 2.703, 0.0, 1.25, 6.928,
    ),
    uff(
        "Cl", 17, 1.044, 180.0, 3.947, 0.227, 2.348, 0.0, 1.25, 8.564,
    ),
    uff("Br", 35, 1.192, 180.0, 4.189, 0.251, 2.519, 0.0, 0.7, 7.790),
    uff("I_", 53, 1.382, 180.0, 4.500, 0.339, 2.650, 0.0, 0.2, 6.822),
];

/// The UFF type with `label`, if the table has it.
pub fn uff_type(label: &str) -> Option<&'static UffType> {
    UFF_TYPES.iter().find(|t| t.label == label)
}

/// Elements that form exactly one covalent bond (H and the halogens): their bond order is 1 for the bond energy.
pub fn is_monovalent(number: u8) -> bool {
    matches!(number, 1 | 9 | 17 | 35 | 53)
}

/// Average bond enthalpies in kJ/mol: (Z_a, Z_b with Z_a ≤ Z_b, bond order, enthalpy).
///
/// Source: general-chemistry tables of average bond enthalpies (e.g. Brown,
/// LeMay & Bursten, Table 8.4). C=O is the carbonyl value (745 kJ/mol).
pub const BOND_ENTHALPIES: [(u8, u8, f64, f64); 44] = [
    (1, 1, 1.0, 436.0),
    (1, 6, 1.0, 413.0),
    (1, 7, 1.0, 391.0),
    (1, 8, 1.0, 463.0),
    (1, 9, 1.0, 567.0),
    (1, 14, 1.0, 323.0),
    (1, 15, 1.0, 322.0),
    (1, 16, 1.0, 339.0),
    (1, 17, 1.0, 431.0),
    (1, 35, 1.0, 366.0),
    (1, 53, 1.0, 299.0),
    (6, 6, 1.0, 348.0),
    (6, 6, 2.0, 614.0),
    (6, 6, 3.0, 839.0),
    (6, 7, 1.0, 293.0),
    (6, 7, 2.0, 615.0),
    (6, 7, 3.0, 891.0),
    (6, 8, 1.0, 358.0),
    (6, 8, 2.0, 745.0),
    (6, 8, 3.0, 1072.0),
    (6, 9, 1.0, 485.0),
    (6, 14, 1.0, 301.0),
    (6, 16, 1.0, 259.0),
    (6, 16, 2.0, 477.0),
    (6, 17, 1.0, 328.0),
    (6, 35, 1.0, 276.0),
    (6, 53, 1.0, 240.0),
    (7, 7, 1.0, 163.0),
    (7, 7, 2.0, 418.0),
    (7, 7, 3.0, 941.0),
    (7, 8, 1.0, 201.0),
    (7, 8, 2.0, 607.0),
    (8, 8, 1.0, 146.0),
    (8, 8, 2.0, 495.0),
    (8, 14, 1.0, 368.0),
    (8, 15, 1.0, 335.0),
    (8, 16, 2.0, 523.0),
    (9, 9, 1.0, 155.0),
    (14, 14, 1.0, 226.0),
    (16, 16, 1.0, 266.0),
    (17, 17, 1.0, 242.0),
    (35, 35, 1.0, 193.0),
    (53, 53, 1.0, 151.0),
    (15, 15, 1.0, 201.0),
];

/// Bond dissociation energy in eV of a bond of order `order` between elements `a` and `b`.
///
/// Piecewise-linear in the order between tabulated orders, proportional to
/// the order below the lowest and above the highest tabulated one; UFF's
/// 70 kcal/mol per unit order for pairs not in [`BOND_ENTHALPIES`].
/// Bonds to H and halogens count as single whatever their length.
pub fn bond_energy(a: u8, b: u8, order: f64) -> f64 {
    let (a, b) = if a <= b { (a, b) } else { (b, a) };
    let order = if is_monovalent(a) || is_monovalent(b) {
        1.0
    } else {
        order
    };
    let mut points: Vec<(f64, f64)> = BOND_ENTHALPIES
        .iter()
        .filter(|&&(x, y, _, _)| x == a && y == b)
        .map(|&(_, _, n, h)| (n, h * KJ_PER_MOL))
        .collect();
    if points.is_empty() {
        return order * UFF_BOND_ENERGY_PER_ORDER * KCAL_PER_MOL;
    }
    points.sort_by(|p, q| p.0.total_cmp(&q.0));
    let (first, last) = (points[0], points[points.len() - 1]);
    if order <= first.0 {
        return first.1 * order / first.0;
    }
    if order >= last.0 {
        return last.1 * order / last.0;
    }
    for window in points.windows(2) {
        let (p, q) = (window[0], window[1]);
        if order <= q.0 {
            let t = (order - p.0) / (q.0 - p.0);
            return p.1 + t * (q.1 - p.1);
        }
    }
    last.1
}

/// UFF's electronegativity correction r_EN in Å (Rappé 1992, eq. 4).
pub fn electronegativity_correction(a: &UffType, b: &UffType) -> f64 {
    let difference = a.electronegativity.sqrt() - b.electronegativity.sqrt();
    a.radius * b.radius * difference * difference
        / (a.electronegativity * a.radius + b.electronegativity * b.radius)
}

/// Bond order n from a bond length r (Å), inverting UFF's natural bond length
/// r = r_i + r_j − λ (r_i + r_j) ln n − r_EN, clamped to [0.5, 3].
pub fn bond_order_from_length(a: &UffType, b: &UffType, length: f64) -> f64 {
    let sum = a.radius + b.radius;
    let single = sum - electronegativity_correction(a, b);
    ((single - length) / (UFF_LAMBDA * sum))
        .exp()
        .clamp(0.5, 3.0)
}

/// UFF's natural bond length in Å for bond order `order` (Rappé 1992, eqs. 2–4).
pub fn natural_bond_length(a: &UffType, b: &UffType, order: f64) -> f64 {
    let sum = a.radius + b.radius;
    sum - UFF_LAMBDA * sum * order.ln() - electronegativity_correction(a, b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(label: &str) -> &'static UffType {
        match uff_type(label) {
            Some(t) => t,
            None => panic!("no UFF type {label}"),
        }
    }

    #[test]
    fn bond_order_inverts_the_natural_length() {
        for (a, b, n) in [
            ("C_3", "C_3", 1.0),
            ("C_2", "C_2", 2.0),
            ("C_2", "O_2", 2.0),
        ] {
            let r = natural_bond_length(t(a), t(b), n);
            let back = bond_order_from_length(t(a), t(b), r);
            assert!((back - n).abs() < 1e-12, "{a}-{b}: {back} vs {n}");
        }
    }

    #[test]
    fn bond_orders_of_typical_lengths_are_chemical() {
        // Ethylene C=C, benzene C–C and an aldehyde C=O.
        let double = bond_order_from_length(t("C_2"), t("C_2"), 1.34);
        let aromatic = bond_order_from_length(t("C_2"), t("C_2"), 1.39);
        let carbonyl = bond_order_from_length(t("C_2"), t("O_2"), 1.21);
        assert!((1.7..2.2).contains(&double), "{double}");
        assert!((1.3..1.7).contains(&aromatic), "{aromatic}");
        assert!((1.8..2.4).contains(&carbonyl), "{carbonyl}");
    }

    #[test]
    fn bond_energies_interpolate_and_fall_back() {
        let single = bond_energy(6, 6, 1.0);
        assert!((single - 348.0 * KJ_PER_MOL).abs() < 1e-12);
        let half = bond_energy(6, 6, 1.5);
        assert!((half - 481.0 * KJ_PER_MOL).abs() < 1e-9);
        // Order symmetric, H always single.
        assert_eq!(bond_energy(8, 6, 2.0), bond_energy(6, 8, 2.0));
        assert_eq!(bond_energy(1, 6, 1.3), bond_energy(6, 1, 1.0));
        // Untabulated pair: UFF's 70 kcal/mol per unit order.
        let fallback = bond_energy(14, 16, 2.0);
        assert!((fallback - 140.0 * KCAL_PER_MOL).abs() < 1e-12);
    }

    #[test]
    fn unit_conversions_agree() {
        // 1 kcal = 4.184 kJ.
        assert!((KCAL_PER_MOL / KJ_PER_MOL - 4.184).abs() < 1e-9);
    }
}
