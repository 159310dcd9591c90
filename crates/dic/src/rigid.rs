//! Rigid-body coordinates of a subsystem: the three Cartesian components of
//! its centre of mass and its orientation as Tait-Bryan angles.
//!
//! The orientation is that of the rotation R which best superposes the
//! reference geometry (the one the coordinates were built from) onto the
//! current one, both about their centres of mass with mass weights: the unit
//! quaternion of the largest eigenvalue of Horn's 4 × 4 matrix (Kneller 1991;
//! Horn 1987). R = R_z(yaw) R_y(pitch) R_x(roll), so the angles are zero at the
//! reference. Their derivatives follow from first-order perturbation theory
//! of that eigenvector, so the Jacobian rows are analytic.
//!
//! A linear subsystem has no rotation about its axis; its two coordinates are
//! the components, perpendicular to the reference axis e, of the rotation
//! vector that turns e into the current axis u ∝ Σ mᵢ sᵢ rᵢ (sᵢ the reference
//! position of atom i along e), which rotates exactly with the molecule.

use atoms::superpose::horn_matrix;
pub use atoms::superpose::rotation_matrix;
use atoms::vector::{cross, dot, norm};
use faer::{Mat, Side};

use crate::error::DicError;
use crate::frame::{centre_of_mass, perpendicular_pair, principal_axis};

/// One Jacobian row of a rigid coordinate: ∂coordinate/∂r_atom per subsystem atom.
pub type RigidRow = Vec<[f64; 3]>;

#[derive(Clone, Debug, PartialEq)]
enum Rotations {
    /// A single atom: translations only.
    None,
    /// A linear subsystem: two rotations perpendicular to its axis.
    Linear {
        axis: [f64; 3],
        a: [f64; 3],
        b: [f64; 3],
        along: Vec<f64>,
    },
    /// Three Tait-Bryan angles.
    Full,
}

/// Translations and rotations of one subsystem, relative to its reference geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidBody {
    masses: Vec<f64>,
    total_mass: f64,
    centre: [f64; 3],
    reference: Vec<[f64; 3]>,
    rotations: Rotations,
}

impl RigidBody {
    /// Rigid coordinates of atoms at `positions` (Å, whole) with `masses`
    /// (amu); `linear` subsystems get two rotations, single atoms none.
    pub fn new(positions: &[[f64; 3]], masses: &[f64], linear: bool) -> Result<Self, DicError> {
        if positions.len() != masses.len() {
            return Err(DicError::Length {
                what: "masses",
                expected: positions.len(),
                found: masses.len(),
            });
        }
        let centre = centre_of_mass(positions, masses);
        let reference: Vec<[f64; 3]> = positions
            .iter()
            .map(|p| [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]])
            .collect();
        let rotations = if positions.len() == 1 {
            Rotations::None
        } else if linear {
            let axis = principal_axis(positions, masses)?;
            let (a, b) = perpendicular_pair(axis);
            let along = reference.iter().map(|r| dot(*r, axis)).collect();
            Rotations::Linear { axis, a, b, along }
        } else {
            Rotations::Full
        };
        Ok(Self {
            masses: masses.to_vec(),
            total_mass: masses.iter().sum(),
            centre,
            reference,
            rotations,
        })
    }

    /// Number of rotations: 3, 2 (linear) or 0 (one atom).
    pub fn n_rotations(&self) -> usize {
        match self.rotations {
            Rotations::None => 0,
            Rotations::Linear { .. } => 2,
            Rotations::Full => 3,
        }
    }

    /// Number of rigid coordinates: 3 translations plus the rotations.
    pub fn len(&self) -> usize {
        3 + self.n_rotations()
    }

    /// Always `false`: there are at least the three translations.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Number of atoms.
    pub fn n_atoms(&self) -> usize {
        self.masses.len()
    }

    /// The coordinates at `positions` (whole, Å): centre-of-mass displacement
    /// from the reference (Å), then the rotation angles (rad).
    pub fn values(&self, positions: &[[f64; 3]]) -> Result<Vec<f64>, DicError> {
        Ok(self.evaluate(positions, false)?.0)
    }

    /// The coordinates and their Jacobian rows at `positions` (whole, Å).
    pub fn values_and_rows(
        &self,
        positions: &[[f64; 3]],
    ) -> Result<(Vec<f64>, Vec<RigidRow>), DicError> {
        self.evaluate(positions, true)
    }

    fn evaluate(
        &self,
        positions: &[[f64; 3]],
        with_rows: bool,
    ) -> Result<(Vec<f64>, Vec<RigidRow>), DicError> {
        let n = self.n_atoms();
        if positions.len() != n {
            return Err(DicError::Length {
                what: "subsystem positions",
                expected: n,
                found: positions.len(),
            });
        }
        let c = centre_of_mass(positions, &self.masses);
        let mut values: Vec<f64> = (0..3).map(|k| c[k] - self.centre[k]).collect();
        let mut rows: Vec<RigidRow> = Vec::new();
        if with_rows {
            for k in 0..3 {
                rows.push(
                    self.masses
                        .iter()
                        .map(|&m| {
                            let mut g = [0.0; 3];
                            g[k] = m / self.total_mass;
                            g
                        })
                        .collect(),
                );
            }
        }
        let centred: Vec<[f64; 3]> = positions
            .iter()
            .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
            .collect();
        match &self.rotations {
            Rotations::None => {}
            Rotations::Full => {
                let (angles, angle_rows) = self.tait_bryan(&centred, with_rows)?;
                values.extend(angles);
                rows.extend(angle_rows);
            }
            Rotations::Linear { axis, a, b, along } => {
                let (angles, angle_rows) =
                    self.linear_tilt(&centred, *axis, *a, *b, along, with_rows)?;
                values.extend(angles);
                rows.extend(angle_rows);
            }
        }
        Ok((values, rows))
    }

    /// Yaw, pitch and roll of the best superposition of the reference onto
    /// `centred`, with their gradients.
    fn tait_bryan(
        &self,
        centred: &[[f64; 3]],
        with_rows: bool,
    ) -> Result<([f64; 3], Vec<RigidRow>), DicError> {
        // S_ab = Σ w r_a y_b (reference r, current y, both centred).
        let mut s = [[0.0; 3]; 3];
        for ((r, y), &w) in self.reference.iter().zip(centred).zip(&self.masses) {
            for a in 0..3 {
                for b in 0..3 {
                    s[a][b] += w * r[a] * y[b];
                }
            }
        }
        let n = horn_matrix(&s);
        let evd = Mat::<f64>::from_fn(4, 4, |i, j| n[i][j])
            .self_adjoint_eigen(Side::Lower)
            .map_err(|_| DicError::Decomposition {
                what: "eigendecomposition",
                size: 4,
            })?;
        let u = evd.U();
        let lambda = evd.S().column_vector();
        let mut q: [f64; 4] = std::array::from_fn(|i| u[(i, 3)]);
        if q[0] < 0.0 {
            q = q.map(|x| -x);
        }
        let gap = lambda[3] - lambda[2];
        if gap <= 1e-10 * lambda[3].abs().max(1e-300) {
            // Degenerate superposition (collinear atoms): the orientation is undefined.
            return Err(DicError::UndefinedOrientation);
        }
        let (angles, d_angles) = angles_from_quaternion(q);
        if !with_rows {
            return Ok((angles, Vec::new()));
        }
        // dq/dS_ab = Σ_k v_k (v_kᵀ N(E_ab) q) / (λ_max − λ_k), k over the other eigenvectors.
        let mut dq_ds = [[[0.0; 4]; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                let mut e = [[0.0; 3]; 3];
                e[a][b] = 1.0;
                let ne = horn_matrix(&e);
                let neq: [f64; 4] = std::array::from_fn(|i| (0..4).map(|j| ne[i][j] * q[j]).sum());
                let mut dq = [0.0; 4];
                for k in 0..3 {
                    let vk: [f64; 4] = std::array::from_fn(|i| u[(i, k)]);
                    let coefficient =
                        (0..4).map(|i| vk[i] * neq[i]).sum::<f64>() / (lambda[3] - lambda[k]);
                    for i in 0..4 {
                        dq[i] += coefficient * vk[i];
                    }
                }
                dq_ds[a][b] = dq;
            }
        }
        // dS_ab/dy_ib = w_i r_ia; centring drops out because Σ w r = 0.
        let mut rows: Vec<RigidRow> = vec![vec![[0.0; 3]; self.n_atoms()]; 3];
        for (i, (r, &w)) in self.reference.iter().zip(&self.masses).enumerate() {
            for b in 0..3 {
                let mut dq = [0.0; 4];
                for a in 0..3 {
                    for m in 0..4 {
                        dq[m] += w * r[a] * dq_ds[a][b][m];
                    }
                }
                for (angle, row) in rows.iter_mut().enumerate() {
                    row[i][b] = (0..4).map(|m| d_angles[angle][m] * dq[m]).sum();
                }
            }
        }
        Ok((angles, rows))
    }

    /// The two tilt coordinates of a linear subsystem and their gradients.
    fn linear_tilt(
        &self,
        centred: &[[f64; 3]],
        axis: [f64; 3],
        a: [f64; 3],
        b: [f64; 3],
        along: &[f64],
        with_rows: bool,
    ) -> Result<([f64; 2], Vec<RigidRow>), DicError> {
        let mut w = [0.0; 3];
        for ((y, &m), &s) in centred.iter().zip(&self.masses).zip(along) {
            for k in 0..3 {
                w[k] += m * s * y[k];
            }
        }
        let length = norm(w);
        if length <= 0.0 || !length.is_finite() {
            return Err(DicError::UndefinedOrientation);
        }
        let u = w.map(|x| x / length);
        let cos = dot(axis, u).clamp(-1.0, 1.0);
        let exu = cross(axis, u);
        let sin = norm(exu);
        let alpha = sin.atan2(cos);
        // ω = f(α) (e × u), f = α / sin α; g = f'(α) / sin α; series near α = 0.
        let (f, g) = if alpha < 1e-4 {
            (
                1.0 + alpha * alpha / 6.0,
                1.0 / 3.0 + 2.0 * alpha * alpha / 15.0,
            )
        } else {
            (alpha / sin, (sin - alpha * cos) / (sin * sin * sin))
        };
        let omega = exu.map(|x| f * x);
        let values = [dot(omega, a), dot(omega, b)];
        if !with_rows {
            return Ok((values, Vec::new()));
        }
        // dω = −g (e·du)(e × u) + f (e × du), du = (I − u uᵀ) dw / |w|, dw = m s dy.
        let mut rows: Vec<RigidRow> = vec![vec![[0.0; 3]; self.n_atoms()]; 2];
        for i in 0..self.n_atoms() {
            let weight = self.masses[i] * along[i] / length;
            for k in 0..3 {
                let mut dw = [0.0; 3];
                dw[k] = weight;
                let du: [f64; 3] = std::array::from_fn(|j| dw[j] - u[j] * dot(u, dw));
                let e_du = dot(axis, du);
                let e_x_du = cross(axis, du);
                let d_omega: [f64; 3] = std::array::from_fn(|j| -g * e_du * exu[j] + f * e_x_du[j]);
                rows[0][i][k] = dot(d_omega, a);
                rows[1][i][k] = dot(d_omega, b);
            }
        }
        Ok((values, rows))
    }
}

/// The rotation R_z(yaw) R_y(pitch) R_x(roll).
pub fn tait_bryan_matrix(yaw: f64, pitch: f64, roll: f64) -> [[f64; 3]; 3] {
    let (sy, cy) = yaw.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sr, cr) = roll.sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// Yaw, pitch, roll of the rotation of quaternion q and their gradients with respect to q.
fn angles_from_quaternion(q: [f64; 4]) -> ([f64; 3], [[f64; 4]; 3]) {
    let [q0, q1, q2, q3] = q;
    let r = rotation_matrix(q);
    let d_r00 = [2.0 * q0, 2.0 * q1, -2.0 * q2, -2.0 * q3];
    let d_r10 = [2.0 * q3, 2.0 * q2, 2.0 * q1, 2.0 * q0];
    let d_r20 = [-2.0 * q2, 2.0 * q3, -2.0 * q0, 2.0 * q1];
    let d_r21 = [2.0 * q1, 2.0 * q0, 2.0 * q3, 2.0 * q2];
    let d_r22 = [2.0 * q0, -2.0 * q1, -2.0 * q2, 2.0 * q3];
    // d atan2(y, x) = (x dy − y dx) / (x² + y²)
    let atan2_gradient = |y: f64, x: f64, dy: [f64; 4], dx: [f64; 4]| -> [f64; 4] {
        let r2 = x * x + y * y;
        std::array::from_fn(|m| (x * dy[m] - y * dx[m]) / r2)
    };
    let yaw = r[1][0].atan2(r[0][0]);
    let d_yaw = atan2_gradient(r[1][0], r[0][0], d_r10, d_r00);
    let h = r[2][1].hypot(r[2][2]);
    let d_h: [f64; 4] = std::array::from_fn(|m| (r[2][1] * d_r21[m] + r[2][2] * d_r22[m]) / h);
    let pitch = (-r[2][0]).atan2(h);
    let d_pitch = atan2_gradient(-r[2][0], h, d_r20.map(|x| -x), d_h);
    let roll = r[2][1].atan2(r[2][2]);
    let d_roll = atan2_gradient(r[2][1], r[2][2], d_r21, d_r22);
    ([yaw, pitch, roll], [d_yaw, d_pitch, d_roll])
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn apply(r: &[[f64; 3]; 3], p: [f64; 3], shift: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|i| (0..3).map(|j| r[i][j] * p[j]).sum::<f64>() + shift[i])
    }

    fn methane() -> (Vec<[f64; 3]>, Vec<f64>) {
        (
            vec![
                [0.0, 0.0, 0.0],
                [0.63, 0.63, 0.63],
                [-0.63, -0.63, 0.63],
                [-0.63, 0.63, -0.63],
                [0.66, -0.61, -0.64],
            ],
            vec![12.011, 1.008, 1.008, 1.008, 1.008],
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// A rigid rotation and translation of the reference is recovered exactly.
        #[test]
        fn recovers_rigid_motion(
            yaw in -1.2f64..1.2, pitch in -1.2f64..1.2, roll in -1.2f64..1.2,
            shift in prop::array::uniform3(-3.0f64..3.0),
        ) {
            let (positions, masses) = methane();
            let body = RigidBody::new(&positions, &masses, false).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let r = tait_bryan_matrix(yaw, pitch, roll);
            let c = centre_of_mass(&positions, &masses);
            let moved: Vec<[f64; 3]> = positions
                .iter()
                .map(|p| apply(&r, [p[0] - c[0], p[1] - c[1], p[2] - c[2]], [c[0] + shift[0], c[1] + shift[1], c[2] + shift[2]]))
                .collect();
            let values = body.values(&moved).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let expected = [shift[0], shift[1], shift[2], yaw, pitch, roll];
            for k in 0..6 {
                prop_assert!((values[k] - expected[k]).abs() < 1e-10, "{k}: {} vs {}", values[k], expected[k]);
            }
        }

        /// Analytic Jacobian rows match central finite differences on distorted geometries.
        #[test]
        fn rows_match_finite_differences(
            noise in prop::collection::vec(prop::array::uniform3(-0.3f64..0.3), 5),
            angles in prop::array::uniform3(-0.8f64..0.8),
            linear in any::<bool>(),
        ) {
            let (positions, masses) = if linear {
                (vec![[0.1, 0.2, -1.2], [0.1, 0.2, 0.0], [0.1, 0.2, 1.1]], vec![16.0, 12.0, 14.0])
            } else {
                methane()
            };
            let body = RigidBody::new(&positions, &masses, linear).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let r = tait_bryan_matrix(angles[0], angles[1], angles[2]);
            let x: Vec<[f64; 3]> = positions
                .iter()
                .zip(&noise)
                .map(|(p, d)| apply(&r, *p, [d[0], d[1], d[2]]))
                .collect();
            let (_, rows) = body.values_and_rows(&x).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(rows.len(), body.len());
            let h = 1e-5;
            for i in 0..x.len() {
                for k in 0..3 {
                    let mut plus = x.clone();
                    let mut minus = x.clone();
                    plus[i][k] += h;
                    minus[i][k] -= h;
                    let vp = body.values(&plus).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    let vm = body.values(&minus).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    for (c, row) in rows.iter().enumerate() {
                        let fd = (vp[c] - vm[c]) / (2.0 * h);
                        prop_assert!((fd - row[i][k]).abs() < 1e-6, "coordinate {c}, atom {i}, axis {k}: fd {fd} analytic {}", row[i][k]);
                    }
                }
            }
        }
    }

    #[test]
    fn linear_tilt_recovers_small_rotations_and_ignores_spin() -> Result<(), DicError> {
        let positions = vec![[0.0, 0.0, -1.16], [0.0, 0.0, 0.0], [0.0, 0.0, 1.16]];
        let masses = vec![16.0, 12.0, 16.0];
        let body = RigidBody::new(&positions, &masses, true)?;
        assert_eq!(body.len(), 5);
        // Spinning about the axis does nothing to collinear atoms; tilting by
        // 0.3 rad about x gives a rotation vector of length 0.3 perpendicular to z.
        let r = tait_bryan_matrix(0.0, 0.0, 0.3);
        let moved: Vec<[f64; 3]> = positions.iter().map(|p| apply(&r, *p, [0.0; 3])).collect();
        let values = body.values(&moved)?;
        assert_relative_eq!(values[3].hypot(values[4]), 0.3, epsilon = 1e-12);
        Ok(())
    }
}
