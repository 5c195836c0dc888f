//! The single-contact laboratory (`conbal contact`): drives one contact, with any law, along a
//! path of segments, each moving linearly from the state at its start to its targets in equal
//! increments. Normal: by force or by overlap; tangential: a 2-vector in the tangent plane, by
//! force or by displacement. Force targets are met at every increment by solving for the
//! displacements (Newton with a finite-difference Jacobian and backtracking).
//!
//! Laws with rolling resistance are driven in rotation too: the relative rolling rotation (the
//! two tangent-plane components) and the twist about the normal move linearly to their targets.
//!
//! Conventions: the normal is x3, the tangent plane is (x1, x2). `disp_t` is the displacement of
//! sphere 2 relative to sphere 1; `ft` is the tangential load transmitted by the contact, with the
//! sign of the displacement that produced it (T = k δt on first loading; the contact force on
//! sphere 2 is −T); `fn` is compressive positive. Likewise `roll` and `twist` are rotations of
//! sphere 2 relative to sphere 1 (rad) and `mr`, `mt` the moments that resist them, with the sign
//! of the rotation that loads them (M = k_r θ on first loading; the moment on sphere 2 is −M).

use crate::law::LawSpec;
use crate::law::{Kinematics, Law, PairConst};
use glam::DVec3;

/// What a segment drives in the normal direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Normal {
    /// Normal force target (N), ≥ 0.
    Force(f64),
    /// Overlap target (m), ≥ 0.
    Overlap(f64),
}

/// What a segment drives in the tangent plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Tangential {
    /// Tangential load target (N).
    Force([f64; 2]),
    /// Tangential displacement target (m).
    Displacement([f64; 2]),
}

/// One segment of a laboratory path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Number of equal increments (≥ 1).
    pub increments: usize,
    /// Normal control and target.
    pub normal: Normal,
    /// Tangential control and target.
    pub tangential: Tangential,
    /// Relative rolling rotation target (rad), the two tangent-plane components.
    pub rolling: [f64; 2],
    /// Relative twist target about the normal (rad).
    pub twisting: f64,
}

/// One output row (one increment).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    /// Segment, from 1.
    pub segment: usize,
    /// Increment within the segment, from 1.
    pub increment: usize,
    /// Overlap δ (m).
    pub overlap: f64,
    /// Tangential displacement (m).
    pub disp_t: [f64; 2],
    /// Normal force (N).
    pub fn_: f64,
    /// Tangential load (N).
    pub ft: [f64; 2],
    /// Relative rolling rotation (rad).
    pub roll: [f64; 2],
    /// Rolling moment (N m).
    pub mr: [f64; 2],
    /// Relative twist (rad).
    pub twist: f64,
    /// Twisting moment (N m).
    pub mt: f64,
    /// Cumulative dissipation by friction and by rolling and twisting slip (J).
    pub dissipated: f64,
}

/// A target the law cannot reach.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("segment {segment}, increment {increment}: {msg}")]
pub struct LabError {
    /// Segment, from 1.
    pub segment: usize,
    /// Increment, from 1.
    pub increment: usize,
    /// What went wrong.
    pub msg: String,
}

/// Relative residual to which force targets are met.
pub const TOLERANCE: f64 = 1e-10;

/// Runs `segments` with `law` on a pair with constants `c`; one row per increment.
pub fn run(law: &LawSpec, c: &PairConst, segments: &[Segment]) -> Result<Vec<Row>, LabError> {
    match law {
        LawSpec::Spring(l) => drive(l, c, segments),
        LawSpec::Md(l) => drive(l, c, segments),
        LawSpec::SpringRolling(l) => drive(l, c, segments),
        LawSpec::MdRolling(l) => drive(l, c, segments),
    }
}

struct State<H> {
    overlap: f64,
    disp: [f64; 2],
    n: f64,
    t: [f64; 2],
    /// Rolling rotation and twist (rad), moments (N m).
    rot: [f64; 3],
    moment: [f64; 3],
    hist: H,
    dissipated: f64,
}

/// Outcome of one trial increment.
struct Trial<H> {
    n: f64,
    t: [f64; 2],
    moment: [f64; 3],
    hist: H,
    work: f64,
}

fn trial<L: Law>(
    law: &L,
    c: &PairConst,
    s: &State<L::History>,
    d: f64,
    u: [f64; 2],
    rot: [f64; 3],
) -> Trial<L::History> {
    let mut hist = s.hist.clone();
    if d <= 0.0 {
        return Trial {
            n: 0.0,
            t: [0.0; 2],
            moment: [0.0; 3],
            hist: L::History::default(),
            work: 0.0,
        };
    }
    let k = Kinematics {
        overlap: d,
        overlap_rate: d - s.overlap.max(0.0),
        du_t: DVec3::new(u[0] - s.disp[0], u[1] - s.disp[1], 0.0),
        normal: DVec3::Z,
        dw: DVec3::new(rot[0] - s.rot[0], rot[1] - s.rot[1], rot[2] - s.rot[2]),
        dt: 1.0,
    };
    let o = law.force(c, &k, &mut hist);
    Trial {
        n: o.fn_total,
        t: [-o.ft.x, -o.ft.y],
        moment: [-o.moment.x, -o.moment.y, -o.moment.z],
        hist,
        work: o.friction_work + o.rolling_work,
    }
}

fn norm(v: [f64; 2]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

/// Overlap giving normal force `target` from state `s` (bracketing and bisection-secant).
fn solve_normal<L: Law>(
    law: &L,
    c: &PairConst,
    s: &State<L::History>,
    target: f64,
) -> Result<f64, String> {
    if target <= 0.0 {
        return Ok(0.0);
    }
    let f = |d: f64| trial(law, c, s, d, s.disp, s.rot).n - target;
    let mut lo = 0.0;
    let mut hi = if s.overlap > 0.0 { s.overlap } else { 1e-9 };
    let mut guard = 0;
    while f(hi) < 0.0 {
        lo = hi;
        hi *= 2.0;
        guard += 1;
        if guard > 200 {
            return Err(format!("no overlap gives the normal force {target:.6e} N"));
        }
    }
    let (mut flo, mut fhi) = (f(lo), f(hi));
    for _ in 0..200 {
        // Secant step inside the bracket, bisection when it falls outside.
        let sec = hi - fhi * (hi - lo) / (fhi - flo);
        let x = if sec > lo && sec < hi {
            sec
        } else {
            0.5 * (lo + hi)
        };
        let fx = f(x);
        if fx.abs() <= TOLERANCE * 1e-3 * target || hi - lo <= 1e-15 * hi {
            return Ok(x);
        }
        if fx < 0.0 {
            lo = x;
            flo = fx;
        } else {
            hi = x;
            fhi = fx;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// Tangential displacement giving load `target` at overlap `d` from state `s`.
fn solve_tangential<L: Law>(
    law: &L,
    c: &PairConst,
    s: &State<L::History>,
    d: f64,
    target: [f64; 2],
) -> Result<[f64; 2], String> {
    let here = trial(law, c, s, d, s.disp, s.rot);
    let (n, cur) = (here.n, here.t);
    let cap = law.friction() * n;
    let tt = norm(target);
    if n <= 0.0 {
        return if tt == 0.0 {
            Ok(s.disp)
        } else {
            Err(format!(
                "a tangential force ({tt:.6e} N) needs a normal force; the contact is open"
            ))
        };
    }
    if tt > cap * (1.0 + 1e-12) {
        return Err(format!(
            "tangential force {tt:.6e} N exceeds the friction limit μN = {cap:.6e} N"
        ));
    }
    let tol = TOLERANCE * tt.max(1e-3 * cap);
    let kt = law.stiffness(c, d, &s.hist).kt.max(1e-300);
    let res = |u: [f64; 2]| {
        let t = trial(law, c, s, d, u, s.rot).t;
        [t[0] - target[0], t[1] - target[1]]
    };
    let mut u = [
        s.disp[0] + (target[0] - cur[0]) / kt,
        s.disp[1] + (target[1] - cur[1]) / kt,
    ];
    let mut r = res(u);
    // Displacement scale: the slip displacement μN / k_t.
    let scale = cap / kt;
    // The Jacobian is probed along e, the direction of the force change, and across it: a path
    // along one line then probes along that line, and the cross probe (which a law may answer
    // with a different representation, as `mindlin-deresiewicz` leaving its exact line) cannot
    // enter the step along e, since the cross residual and response are zero.
    let e = {
        let d = [target[0] - cur[0], target[1] - cur[1]];
        let l = norm(d);
        if l > 0.0 {
            [d[0] / l, d[1] / l]
        } else if tt > 0.0 {
            [target[0] / tt, target[1] / tt]
        } else {
            [1.0, 0.0]
        }
    };
    let pv = [-e[1], e[0]];
    let along = |v: [f64; 2]| [v[0] * e[0] + v[1] * e[1], v[0] * pv[0] + v[1] * pv[1]];
    // Once within the tolerance, up to two more steps polish the solution while they still
    // lower the residual: a force along a line then gives displacements on that line to
    // round-off, not to the tolerance (which would turn the path by up to 1e-9 rad).
    let mut polish = 0;
    for _ in 0..100 {
        if norm(r) <= tol {
            if polish == 2 || norm(r) == 0.0 {
                return Ok(u);
            }
            polish += 1;
        }
        let h = 1e-7 * scale.max(norm([u[0] - s.disp[0], u[1] - s.disp[1]]));
        let (ra, r1, r2) = (
            along(r),
            along(res([u[0] + h * e[0], u[1] + h * e[1]])),
            along(res([u[0] + h * pv[0], u[1] + h * pv[1]])),
        );
        let j = [
            [(r1[0] - ra[0]) / h, (r2[0] - ra[0]) / h],
            [(r1[1] - ra[1]) / h, (r2[1] - ra[1]) / h],
        ];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        let (se, sp) = if det.abs() > 1e-30 * kt * kt {
            (
                -(j[1][1] * ra[0] - j[0][1] * ra[1]) / det,
                -(-j[1][0] * ra[0] + j[0][0] * ra[1]) / det,
            )
        } else {
            (-ra[0] / kt, -ra[1] / kt)
        };
        let step = [se * e[0] + sp * pv[0], se * e[1] + sp * pv[1]];
        let mut alpha = 1.0;
        let mut accepted = false;
        for _ in 0..40 {
            let trial_u = [u[0] + alpha * step[0], u[1] + alpha * step[1]];
            let tr = res(trial_u);
            if norm(tr) < norm(r) {
                u = trial_u;
                r = tr;
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    if norm(r) <= tol {
        Ok(u)
    } else {
        Err(format!(
            "could not reach the tangential force (residual {:.3e} N; near sliding at μN = {cap:.6e} N?)",
            norm(r)
        ))
    }
}

fn drive<L: Law>(law: &L, c: &PairConst, segments: &[Segment]) -> Result<Vec<Row>, LabError> {
    let mut s = State {
        overlap: 0.0,
        disp: [0.0; 2],
        n: 0.0,
        t: [0.0; 2],
        rot: [0.0; 3],
        moment: [0.0; 3],
        hist: L::History::default(),
        dissipated: 0.0,
    };
    let mut rows = Vec::new();
    for (si, seg) in segments.iter().enumerate() {
        let (d0, u0, n0, t0, r0) = (s.overlap, s.disp, s.n, s.t, s.rot);
        let inc = seg.increments.max(1);
        for i in 1..=inc {
            let f = i as f64 / inc as f64;
            let lerp = |a: f64, b: f64| a + (b - a) * f;
            let err = |msg: String| LabError {
                segment: si + 1,
                increment: i,
                msg,
            };
            let d = match seg.normal {
                Normal::Overlap(target) => lerp(d0, target),
                Normal::Force(target) => solve_normal(law, c, &s, lerp(n0, target)).map_err(err)?,
            };
            let u = match seg.tangential {
                Tangential::Displacement(target) => {
                    [lerp(u0[0], target[0]), lerp(u0[1], target[1])]
                }
                Tangential::Force(target) => {
                    let tgt = [lerp(t0[0], target[0]), lerp(t0[1], target[1])];
                    solve_tangential(law, c, &s, d, tgt).map_err(err)?
                }
            };
            let rot = [
                lerp(r0[0], seg.rolling[0]),
                lerp(r0[1], seg.rolling[1]),
                lerp(r0[2], seg.twisting),
            ];
            let tr = trial(law, c, &s, d, u, rot);
            s.dissipated += tr.work;
            s = State {
                overlap: d,
                disp: u,
                n: tr.n,
                t: tr.t,
                rot,
                moment: tr.moment,
                hist: tr.hist,
                dissipated: s.dissipated,
            };
            rows.push(Row {
                segment: si + 1,
                increment: i,
                overlap: d,
                disp_t: u,
                fn_: s.n,
                ft: s.t,
                roll: [rot[0], rot[1]],
                mr: [s.moment[0], s.moment[1]],
                twist: rot[2],
                mt: s.moment[2],
                dissipated: s.dissipated,
            });
        }
    }
    Ok(rows)
}
