//! The periodic cell (step 2 of the flow): cell matrix H, velocity gradient L, image shifts.
//!
//! The cell is the parallelepiped spanned by the columns of H (3D) or the parallelogram spanned
//! by its first two columns (2D; the third column holds the monolayer thickness and is never a
//! period). A velocity gradient L (tension-positive, as a rate: ẋ = L x) deforms it, dH/dt = L H.
//! A requested change of L takes effect at the start of the next step (see `World::step`).

use crate::math::Dim;
use glam::{DMat3, DVec3, IVec3};
use serde::{Deserialize, Serialize};

/// A periodic cell with its current velocity gradient.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cell {
    /// Dimension: in 2D only x1, x2 are periodic.
    pub dim: Dim,
    /// Cell matrix H: columns are the cell vectors (m).
    pub h: DMat3,
    /// Velocity gradient L (1/s), tension positive: the affine velocity field is v = L x.
    pub l: DMat3,
    /// Monolayer thickness t used for the 2D stress volume V = A t (m); unused in 3D.
    pub thickness: f64,
}

impl Cell {
    /// An orthogonal cell with edge lengths `size` (2D: size.z is ignored and set to `thickness`).
    pub fn orthogonal(dim: Dim, size: DVec3, thickness: f64) -> Cell {
        let size = match dim {
            Dim::Three => size,
            Dim::Two => DVec3::new(size.x, size.y, thickness),
        };
        Cell {
            dim,
            h: DMat3::from_diagonal(size),
            l: DMat3::ZERO,
            thickness,
        }
    }

    /// Volume used for stress (m³): det H in 3D, area × thickness in 2D.
    pub fn volume(&self) -> f64 {
        match self.dim {
            Dim::Three => self.h.determinant(),
            Dim::Two => self.area() * self.thickness,
        }
    }

    /// In-plane area of a 2D cell (m²).
    pub fn area(&self) -> f64 {
        let a = self.h.x_axis;
        let b = self.h.y_axis;
        (a.x * b.y - a.y * b.x).abs()
    }

    /// Fractional coordinates s = H⁻¹ x.
    #[inline]
    pub fn fractional(&self, h_inv: &DMat3, x: DVec3) -> DVec3 {
        let mut s = *h_inv * x;
        if self.dim == Dim::Two {
            s.z = 0.0;
        }
        s
    }

    /// Shift of a periodic image with integer index `k` (m): H k.
    #[inline]
    pub fn shift(&self, k: IVec3) -> DVec3 {
        self.h * k.as_dvec3()
    }

    /// Wraps a position into the cell; returns the wrapped position and the integer shift m with
    /// x_wrapped = x + H m.
    pub fn wrap(&self, h_inv: &DMat3, x: DVec3) -> (DVec3, IVec3) {
        let s = self.fractional(h_inv, x);
        let m = IVec3::new(
            -(s.x.floor() as i32),
            -(s.y.floor() as i32),
            if self.dim == Dim::Three {
                -(s.z.floor() as i32)
            } else {
                0
            },
        );
        if m == IVec3::ZERO {
            (x, m)
        } else {
            (x + self.shift(m), m)
        }
    }

    /// Perpendicular widths of the cell across each pair of faces (m); 2D: third is +∞.
    pub fn widths(&self) -> DVec3 {
        match self.dim {
            Dim::Three => {
                let (a, b, c) = (self.h.x_axis, self.h.y_axis, self.h.z_axis);
                let v = self.h.determinant().abs();
                DVec3::new(
                    v / b.cross(c).length(),
                    v / c.cross(a).length(),
                    v / a.cross(b).length(),
                )
            }
            Dim::Two => {
                let area = self.area();
                DVec3::new(
                    area / self.h.y_axis.truncate().length(),
                    area / self.h.x_axis.truncate().length(),
                    f64::INFINITY,
                )
            }
        }
    }

    /// Lattice reduction: replaces the cell vectors by an equivalent basis of the same periodic
    /// lattice (H ← H U, U integer with det U = 1) until every pair satisfies
    /// |h_a · h_b| ≤ ½ |h_b|² (pairwise Lagrange–Gauss reduction). A cell sheared to large strain
    /// then keeps wide faces, so the bin search stays O(N). Returns the integer matrix M = U⁻¹
    /// that re-expresses image indices: k' = M k. Only the in-plane vectors are used in 2D.
    pub fn reduce(&mut self) -> [[i32; 3]; 3] {
        let nd = self.dim.n();
        let mut m = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
        for _ in 0..64 {
            let mut changed = false;
            for a in 0..nd {
                for b in 0..nd {
                    if a == b {
                        continue;
                    }
                    let (ha, hb) = (self.h.col(a), self.h.col(b));
                    let r = ha.dot(hb) / hb.length_squared();
                    if r.abs() <= 0.5 + 1e-12 {
                        continue;
                    }
                    let c = r.round();
                    // h_a ← h_a − c h_b; then k_b' = k_b + c k_a (same lattice point).
                    *self.h.col_mut(a) = ha - hb * c;
                    let ci = c as i32;
                    let row_a = m[a];
                    for (x, y) in m[b].iter_mut().zip(row_a) {
                        *x += ci * y;
                    }
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        m
    }

    /// Advances H by one step with the current L: H ← (I + L dt) H.
    pub fn advance(&mut self, dt: f64) {
        self.h += self.l * self.h * dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reduction_keeps_the_lattice() {
        // Simple shear γ = 2.7 of a 3 × 2 × 1.5 box, plus a little of x3 along x2.
        let mut c = Cell::orthogonal(Dim::Three, DVec3::new(3.0, 2.0, 1.5), 0.0);
        c.h.y_axis.x = 2.7 * 2.0;
        c.h.z_axis.y = 0.4 * 1.5;
        let before = c.clone();
        let m = c.reduce();
        // Every vector pair is reduced.
        for a in 0..3 {
            for b in 0..3 {
                if a != b {
                    let r = c.h.col(a).dot(c.h.col(b)) / c.h.col(b).length_squared();
                    assert!(r.abs() <= 0.5 + 1e-12, "{a},{b}: {r}");
                }
            }
        }
        assert!((c.h.determinant() - before.h.determinant()).abs() < 1e-12);
        assert!(c.widths().min_element() > before.widths().min_element());
        // Any lattice point H k is the lattice point H' (M k).
        for k in [
            IVec3::new(1, 0, 0),
            IVec3::new(0, 1, 0),
            IVec3::new(-2, 3, 1),
        ] {
            let kk = IVec3::new(
                m[0][0] * k.x + m[0][1] * k.y + m[0][2] * k.z,
                m[1][0] * k.x + m[1][1] * k.y + m[1][2] * k.z,
                m[2][0] * k.x + m[2][1] * k.y + m[2][2] * k.z,
            );
            assert!((before.shift(k) - c.shift(kk)).length() < 1e-12, "{k}");
        }
    }
    #[test]
    fn wrap_and_widths_sheared() {
        let mut c = Cell::orthogonal(Dim::Three, DVec3::new(2.0, 3.0, 4.0), 0.0);
        c.h.y_axis.x = 1.0; // shear the second vector along x1
        let hi = c.h.inverse();
        let (x, m) = c.wrap(&hi, DVec3::new(-0.5, 3.5, 4.5));
        let s = hi * x;
        assert!(s.min_element() >= 0.0 && s.max_element() < 1.0);
        assert_eq!(m, IVec3::new(1, -1, -1));
        // widths: V = 24; |b × c| = |(1,3,0) × (0,0,4)| = |(12,-4,0)| = √160
        let w = c.widths();
        assert!((w.x - 24.0 / 160f64.sqrt()).abs() < 1e-12);
        assert!((w.y - 3.0).abs() < 1e-12);
        assert!((w.z - 4.0).abs() < 1e-12);
    }
}
