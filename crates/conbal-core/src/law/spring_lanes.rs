//! `hertz-mindlin` lane by lane: the contacts of a block of the force loop updated several per
//! instruction, bit-identical to the contact-by-contact [`Law::force`].

use super::{rotate_tangent, LaneOut, Lanes, SpringHistory, SpringLaw, BLOCK};
use glam::DVec3;

impl SpringLaw {
    /// `hertz-mindlin` ([`rotate_tangent`] and [`Law::force`]) lane by lane, without branches, so
    /// that the compiler works on several contacts per instruction: every lane sees the scalar
    /// code's operations in the scalar code's order, and the outcome of each of its branches is
    /// selected, which gives its numbers bit for bit. Twists of 1e-3 rad or more (which take the
    /// library sine and cosine) are redone one contact at a time.
    // Lane loops index several arrays by lane, which is the shape the vectorizer needs.
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    #[inline(always)]
    pub(super) fn hertz_mindlin_lanes<const VISCOUS: bool>(
        &self,
        e_star: f64,
        g_star: f64,
        k: &Lanes,
        dt: f64,
        pair: &[usize; BLOCK],
        hist: &mut [SpringHistory],
        out: &mut LaneOut,
    ) {
        let m = k.len.min(BLOCK);
        // The inputs are gathered into the output arrays (no scratch to clear): the stored
        // tangential force into `ft`, R* into `fn_total`, m* into `viscous_work`; each lane reads
        // its input before it writes its result.
        for c in 0..m {
            let q = pair[c];
            let ft = hist[q].ft;
            out.ft[0][c] = ft.x;
            out.ft[1][c] = ft.y;
            out.ft[2][c] = ft.z;
            out.fn_total[c] = k.r_star[c];
            if VISCOUS {
                out.viscous_work[c] = k.m_star[c];
            }
        }
        let ft = &mut out.ft;
        for c in 0..m {
            let (vx, vy, vz) = (ft[0][c], ft[1][c], ft[2][c]);
            let (nx, ny, nz) = (k.n[0][c], k.n[1][c], k.n[2][c]);
            // rotate_tangent, every branch computed.
            let len2 = vx * vx + vy * vy + vz * vz;
            let vn = nx * vx + ny * vy + nz * vz;
            let (px, py, pz) = (vx - nx * vn, vy - ny * vn, vz - nz * vn);
            let vn2 = vn * vn;
            let x = vn2 / len2;
            let series = 1.0 + x * (0.5 + 0.375 * x);
            let exact = (1.0 / (1.0 - x)).sqrt();
            let fac = if x < 1e-6 { series } else { exact };
            let keep = x < 1.0 - 1e-12;
            let (px, py, pz) = (px * fac, py * fac, pz * fac);
            let angle = k.twist[c];
            let t2 = angle * angle;
            let s = angle * (1.0 - t2 * (1.0 / 6.0) * (1.0 - t2 * (1.0 / 20.0)));
            let co = 1.0 - t2 * 0.5 * (1.0 - t2 * (1.0 / 12.0) * (1.0 - t2 * (1.0 / 30.0)));
            let (cx, cy, cz) = (ny * pz - py * nz, nz * px - pz * nx, nx * py - px * ny);
            let (tx, ty, tz) = (px * co + cx * s, py * co + cy * s, pz * co + cz * s);
            let twisted = angle != 0.0;
            let (rx, ry, rz) = if len2 == 0.0 {
                (vx, vy, vz)
            } else if !keep {
                (0.0, 0.0, 0.0)
            } else if twisted {
                (tx, ty, tz)
            } else {
                (px, py, pz)
            };
            ft[0][c] = rx;
            ft[1][c] = ry;
            ft[2][c] = rz;
        }
        for c in 0..m {
            let angle = k.twist[c];
            if angle.abs() >= 1e-3 || angle.is_nan() {
                let r = rotate_tangent(hist[pair[c]].ft, k.normal(c), angle);
                ft[0][c] = r.x;
                ft[1][c] = r.y;
                ft[2][c] = r.z;
            }
        }
        let mu = self.friction;
        let beta = self.viscous_damping;
        for c in 0..m {
            let overlap = k.overlap[c];
            let a = (out.fn_total[c] * overlap).sqrt();
            let fn_el = 4.0 / 3.0 * e_star * a * overlap;
            let kn = 2.0 * e_star * a;
            let kt = 8.0 * g_star * a;
            let mut fx = out.ft[0][c] - k.du[0][c] * kt;
            let mut fy = out.ft[1][c] - k.du[1][c] * kt;
            let mut fz = out.ft[2][c] - k.du[2][c] * kt;
            let cap = mu * fn_el;
            let t2 = fx * fx + fy * fy + fz * fz;
            let slide = t2 > cap * cap;
            let t = t2.sqrt();
            let scale = if t > 0.0 { cap / t } else { 0.0 };
            let work = if kt > 0.0 { cap * (t - cap) / kt } else { 0.0 };
            let f = if slide { scale } else { 1.0 };
            fx *= f;
            fy *= f;
            fz *= f;
            out.ft[0][c] = fx;
            out.ft[1][c] = fy;
            out.ft[2][c] = fz;
            out.sliding[c] = slide;
            out.friction_work[c] = if slide { work } else { 0.0 };
            let mut fn_total = fn_el;
            if VISCOUS {
                let rate = -k.vn[c];
                let fv = 2.0 * beta * (out.viscous_work[c] * kn).sqrt() * rate;
                fn_total = (fn_el + fv).max(0.0);
                out.viscous_work[c] = (fn_total - fn_el) * rate * dt;
            } else {
                out.viscous_work[c] = 0.0;
            }
            out.fn_total[c] = fn_total;
        }
        for c in 0..m {
            hist[pair[c]].ft = DVec3::new(out.ft[0][c], out.ft[1][c], out.ft[2][c]);
        }
    }
}
