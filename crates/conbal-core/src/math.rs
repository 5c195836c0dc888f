//! Small tensor helpers shared by every stage of a step: symmetric parts, deviators, Voigt
//! indexing and the octahedral / 2D invariants of `docs/physics.md`.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// Voigt order used everywhere a user sees tensor components: 11, 22, 33, 12, 13, 23.
pub const VOIGT: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];

/// Names of the Voigt components, matching [`VOIGT`].
pub const VOIGT_NAMES: [&str; 6] = ["11", "22", "33", "12", "13", "23"];

/// Spatial dimension of a simulation: a 2D monolayer (centres on x3 = 0) or a 3D assembly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Dim {
    /// Monolayer of spheres whose centres lie on the plane x3 = 0; motion stays in the plane.
    Two,
    /// Three-dimensional assembly.
    Three,
}

impl Dim {
    /// Number of spatial dimensions (2 or 3).
    pub fn n(self) -> usize {
        match self {
            Dim::Two => 2,
            Dim::Three => 3,
        }
    }
    /// Whether a Voigt component (index into [`VOIGT`]) exists in this dimension.
    pub fn has_component(self, c: usize) -> bool {
        match self {
            Dim::Three => true,
            Dim::Two => matches!(c, 0 | 1 | 3),
        }
    }
}

/// Component (a, b) of a matrix (row a, column b).
#[inline]
pub fn get(m: &DMat3, a: usize, b: usize) -> f64 {
    m.col(b)[a]
}

/// Sets component (a, b) of a matrix.
#[inline]
pub fn set(m: &mut DMat3, a: usize, b: usize, v: f64) {
    let mut c = m.col(b);
    c[a] = v;
    *m.col_mut(b) = c;
}

/// Symmetric part (M + Mᵀ)/2.
pub fn sym(m: &DMat3) -> DMat3 {
    (*m + m.transpose()) * 0.5
}

/// Outer product a ⊗ b (component (i, j) = a_i b_j).
#[inline]
pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// Mean of the normal components in the active dimensions (p for stress: tr/3 in 3D, (s11+s22)/2 in 2D).
pub fn mean_normal(m: &DMat3, dim: Dim) -> f64 {
    match dim {
        Dim::Three => (m.x_axis.x + m.y_axis.y + m.z_axis.z) / 3.0,
        Dim::Two => (m.x_axis.x + m.y_axis.y) * 0.5,
    }
}

/// Deviatoric part in the active dimensions (2D: in-plane, out-of-plane components zeroed).
pub fn deviator(m: &DMat3, dim: Dim) -> DMat3 {
    let p = mean_normal(m, dim);
    let mut d = sym(m);
    match dim {
        Dim::Three => d - DMat3::IDENTITY * p,
        Dim::Two => {
            d.x_axis.x -= p;
            d.y_axis.y -= p;
            d.z_axis = DVec3::ZERO;
            d.x_axis.z = 0.0;
            d.y_axis.z = 0.0;
            d
        }
    }
}

/// Double contraction A:B.
pub fn ddot(a: &DMat3, b: &DMat3) -> f64 {
    a.x_axis.dot(b.x_axis) + a.y_axis.dot(b.y_axis) + a.z_axis.dot(b.z_axis)
}

/// Shear-stress invariant: τoct = √(s:s/3) in 3D; τ = √(((σ11−σ22)/2)² + σ12²) in 2D (docs/physics.md).
pub fn tau_invariant(s: &DMat3, dim: Dim) -> f64 {
    match dim {
        Dim::Three => {
            let d = deviator(s, dim);
            (ddot(&d, &d) / 3.0).sqrt()
        }
        Dim::Two => {
            let a = 0.5 * (get(s, 0, 0) - get(s, 1, 1));
            let b = 0.5 * (get(s, 0, 1) + get(s, 1, 0));
            (a * a + b * b).sqrt()
        }
    }
}

/// Shear-strain invariant: γoct = 2√(e:e/3) in 3D; γ = √((ε11−ε22)² + (2ε12)²) in 2D (docs/physics.md).
pub fn gamma_invariant(e: &DMat3, dim: Dim) -> f64 {
    match dim {
        Dim::Three => {
            let d = deviator(e, dim);
            2.0 * (ddot(&d, &d) / 3.0).sqrt()
        }
        Dim::Two => {
            let a = get(e, 0, 0) - get(e, 1, 1);
            let b = get(e, 0, 1) + get(e, 1, 0);
            (a * a + b * b).sqrt()
        }
    }
}

/// Eigenvalues of a symmetric matrix, ascending (the closed form of the cubic's three real
/// roots: Smith, Comm. ACM 4 (1961) 168).
pub fn sym_eigenvalues(m: &DMat3) -> [f64; 3] {
    let (a11, a22, a33) = (get(m, 0, 0), get(m, 1, 1), get(m, 2, 2));
    let (a12, a13, a23) = (get(m, 0, 1), get(m, 0, 2), get(m, 1, 2));
    let p1 = a12 * a12 + a13 * a13 + a23 * a23;
    let q = (a11 + a22 + a33) / 3.0;
    let p2 = (a11 - q).powi(2) + (a22 - q).powi(2) + (a33 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p == 0.0 {
        return [q; 3];
    }
    let b = (*m - DMat3::from_diagonal(glam::DVec3::splat(q))) * (1.0 / p);
    let r = (0.5 * b.determinant()).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let hi = q + 2.0 * p * phi.cos();
    let lo = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    [lo, 3.0 * q - hi - lo, hi]
}

/// The principal stress ratio σ3 / σ1 of a stress (compression positive): its smallest
/// principal stress over its largest, of the in-plane tensor in 2D. After one-dimensional
/// compression it is K0, the lateral over the axial stress. 0 for a stress with no positive
/// principal value.
pub fn principal_ratio(s: &DMat3, dim: Dim) -> f64 {
    let (lo, hi) = match dim {
        Dim::Two => {
            let (a, b, c) = (get(s, 0, 0), get(s, 1, 1), get(s, 0, 1));
            let mid = 0.5 * (a + b);
            let r = (0.25 * (a - b) * (a - b) + c * c).sqrt();
            (mid - r, mid + r)
        }
        Dim::Three => {
            let e = sym_eigenvalues(s);
            (e[0], e[2])
        }
    };
    if hi > 0.0 {
        lo / hi
    } else {
        0.0
    }
}

/// Scales a direction's deviatoric part so that its largest shear strain, the diameter of its
/// Mohr circle ε_max − ε_min (in the plane in 2D), is 1: the strain along it is then the
/// engineering shear strain of soil dynamics (γ12 for simple shear, ε1 − ε3 for triaxial
/// compression) and the conjugate τ the largest shear stress (σ12, q/2). `None` when it has no
/// deviatoric part.
pub fn normalize_max_shear(d: &DMat3, dim: Dim) -> Option<DMat3> {
    let dv = deviator(d, dim);
    let diameter = match dim {
        Dim::Two => gamma_invariant(&dv, dim),
        Dim::Three => {
            let e = sym_eigenvalues(&dv);
            e[2] - e[0]
        }
    };
    (diameter > 0.0 && diameter.is_finite()).then(|| dv * (1.0 / diameter))
}

/// sin and cos of an angle (rad); below 1e-3 rad by their Taylor series to θ⁵ and θ⁶, which are
/// exact to round-off there (the first omitted terms are below 1e-21 relative), and avoid the
/// library call that would otherwise dominate per-contact rotations of the order of 1e-6 rad.
#[inline]
pub fn sin_cos_small(angle: f64) -> (f64, f64) {
    if angle.abs() < 1e-3 {
        let t2 = angle * angle;
        // Multiplications by the reciprocals: divisions would cost more than the library call.
        let s = angle * (1.0 - t2 * (1.0 / 6.0) * (1.0 - t2 * (1.0 / 20.0)));
        let c = 1.0 - t2 * 0.5 * (1.0 - t2 * (1.0 / 12.0) * (1.0 - t2 * (1.0 / 30.0)));
        (s, c)
    } else {
        angle.sin_cos()
    }
}

/// A deterministic generator of numbers in [−0.5, 0.5) for the unit tests (Knuth's MMIX LCG):
/// the same random cases on every machine, without a generator to build.
#[cfg(test)]
pub(crate) fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eigenvalues of a rotated diagonal matrix are the diagonal's; the max-shear normalization
    /// gives γ12 = 1 for simple shear and ε1 − ε3 = 1 for triaxial compression.
    #[test]
    fn eigenvalues_and_max_shear() {
        let d = DMat3::from_diagonal(glam::DVec3::new(3.0, -1.0, 0.5));
        let r = DMat3::from_rotation_y(0.3) * DMat3::from_rotation_z(1.1);
        let e = sym_eigenvalues(&(r * d * r.transpose()));
        for (x, y) in e.iter().zip([-1.0, 0.5, 3.0]) {
            assert!((x - y).abs() < 1e-12, "{e:?}");
        }
        let mut g = DMat3::ZERO;
        set(&mut g, 0, 1, 7.0);
        set(&mut g, 1, 0, 7.0);
        let n = normalize_max_shear(&g, Dim::Three).unwrap();
        assert!((2.0 * get(&n, 0, 1) - 1.0).abs() < 1e-12);
        let t = normalize_max_shear(
            &DMat3::from_diagonal(glam::DVec3::new(1.0, -0.5, -0.5)),
            Dim::Three,
        )
        .unwrap();
        assert!((get(&t, 0, 0) - get(&t, 2, 2) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn small_angle_sin_cos_matches_library() {
        for &t in &[0.0, 1e-9, -3e-7, 2.5e-5, -9.99e-4, 1e-3, 0.3] {
            let (s, c) = sin_cos_small(t);
            let (s0, c0) = f64::sin_cos(t);
            assert!(
                (s - s0).abs() <= 1e-16 * t.abs().max(1e-300),
                "sin {t}: {s} vs {s0}"
            );
            assert!((c - c0).abs() <= 2e-16, "cos {t}: {c} vs {c0}");
        }
    }

    #[test]
    fn triaxial_gamma_oct_matches_closed_form() {
        // docs/physics.md: for a triaxial path γoct = (2√2/3)(ε1 − ε3).
        let e = DMat3::from_diagonal(DVec3::new(0.01, -0.002, -0.002));
        let g = gamma_invariant(&e, Dim::Three);
        assert!((g - 2.0 * 2f64.sqrt() / 3.0 * 0.012).abs() < 1e-15);
    }

    #[test]
    fn two_d_invariants() {
        let mut s = DMat3::from_diagonal(DVec3::new(3.0, 1.0, 7.0));
        set(&mut s, 0, 1, 0.5);
        set(&mut s, 1, 0, 0.5);
        assert!((tau_invariant(&s, Dim::Two) - (1.0f64 + 0.25).sqrt()).abs() < 1e-15);
        assert!((mean_normal(&s, Dim::Two) - 2.0).abs() < 1e-15);
    }
}
