//! Numeric aliases, so that precision is one switch, and small tensor helpers.

/// The floating-point type of all physics.
pub type Real = f64;
/// 2D vector.
pub type Vec2 = nalgebra::Vector2<Real>;
/// 3D vector.
pub type Vec3 = nalgebra::Vector3<Real>;
/// 2×2 matrix.
pub type Mat2 = nalgebra::Matrix2<Real>;
/// 3×3 matrix.
pub type Mat3 = nalgebra::Matrix3<Real>;

/// Packs a symmetric 3×3 matrix as (xx, yy, zz, xy, xz, yz).
pub fn sym_to_array(m: &Mat3) -> [Real; 6] {
    [
        m[(0, 0)],
        m[(1, 1)],
        m[(2, 2)],
        0.5 * (m[(0, 1)] + m[(1, 0)]),
        0.5 * (m[(0, 2)] + m[(2, 0)]),
        0.5 * (m[(1, 2)] + m[(2, 1)]),
    ]
}

/// Unpacks (xx, yy, zz, xy, xz, yz) into a symmetric 3×3 matrix.
pub fn sym_from_array(a: &[Real; 6]) -> Mat3 {
    Mat3::new(a[0], a[3], a[4], a[3], a[1], a[5], a[4], a[5], a[2])
}

/// exp(κ Δt) for a velocity gradient held constant over the step.
///
/// A material line element then maps exactly as r ← exp(κΔt) r, which keeps conformation
/// tensors positive definite under any flow (E A Eᵀ is congruent to A).
pub fn deformation_step(kappa: &Mat3, dt: Real) -> Mat3 {
    let k = kappa * dt;
    // A 2D gradient has zero z row and column; the general Padé exponential is exact to
    // round-off for the small |κΔt| of a time step and costs little next to the model.
    if k.iter().all(|x| *x == 0.0) {
        return Mat3::identity();
    }
    k.exp()
}
