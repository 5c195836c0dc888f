//! Contact forces of every listed pair (step 5 of the flow, with the kinematics of steps 3–4): in
//! blocks of [`BLOCK`] pairs, each block in four stages — distances (touching pairs listed, the
//! others reset), kinematics, the law, and the forces — with the touching contacts held lane by
//! lane (structures of arrays), so that the kinematics, the lane laws and the forces work on
//! several contacts per instruction. Forces go into a pair-indexed array; the Love–Weber stress
//! and the counts are summed per leaf of particles ([`crate::LEAF`]; into a per-leaf array the
//! caller folds along the fixed tree of [`crate::reduce`]), so nothing depends on the number of
//! threads or processes.

use crate::contact::Pair;
use crate::law::{LaneOut, Lanes, Law, BLOCK};
use crate::math::outer;
use crate::state::{Cell, Particles};
use glam::{DMat3, DVec3};

/// Most leaves of particles one task of the force stage computes (eight: 512 particles).
const TASK_LEAVES: usize = 8;

/// Pairs ahead whose partner j's position, velocity, spin, radius (and mass) are prefetched.
const AHEAD: usize = 24;

/// Size of the step's working set (bytes: pair keys, histories and outputs, the particles'
/// arrays) above which the pair outputs are written with non-temporal stores: about the
/// last-level cache of a laptop or a server core's share (docs/performance.md).
const STREAM_BYTES: usize = 32 << 20;

/// Per-pair output of the force loop: force on j, the torque factor F × n, half the overlap;
/// one cache line each (the sums read them in an order of their own).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub(super) struct PairOut {
    /// Force on j (N).
    pub(super) f: DVec3,
    /// Torque factor F × n (N): the torque on either particle is it times its lever arm.
    pub(super) m: DVec3,
    /// Half the overlap (m): the lever arm is the radius less it.
    pub(super) half_overlap: f64,
}

/// Sums over the pairs of one step.
#[derive(Clone, Copy, serde::Serialize, serde::Deserialize)]
pub(super) struct PairSums {
    /// Σ F ⊗ l (N m).
    pub(super) stress: DMat3,
    /// Σ |F| (N).
    pub(super) fsum: f64,
    /// Contacts.
    pub(super) contacts: usize,
    /// Sliding contacts.
    pub(super) sliding: usize,
    /// Frictional dissipation of the step (J).
    pub(super) friction: f64,
    /// Viscous dissipation of the step (J).
    pub(super) viscous: f64,
    /// Rolling and twisting slip dissipation of the step (J).
    pub(super) rolling: f64,
    /// The first pair (the labels of its particles) whose force is not finite.
    pub(super) bad: Option<(u32, u32)>,
}

impl Default for PairSums {
    // glam's Default for matrices is the identity: spell out the zero.
    fn default() -> PairSums {
        PairSums {
            stress: DMat3::ZERO,
            fsum: 0.0,
            contacts: 0,
            sliding: 0,
            friction: 0.0,
            viscous: 0.0,
            rolling: 0.0,
            bad: None,
        }
    }
}

impl PairSums {
    /// The sums of two sets of pairs (the first pair whose force is not finite from `self` first).
    pub(super) fn add(mut self, o: &PairSums) -> PairSums {
        self.stress += o.stress;
        self.fsum += o.fsum;
        self.contacts += o.contacts;
        self.sliding += o.sliding;
        self.friction += o.friction;
        self.viscous += o.viscous;
        self.rolling += o.rolling;
        self.bad = self.bad.or(o.bad);
        self
    }
}

/// What the force loop gathers for the touching pairs of a block, lane by lane (scratch of
/// [`pair_forces`]): lane c is the pair `pair[c]` of the chunk.
struct Gather {
    pair: [usize; BLOCK],
    /// Branch vector from i to j (m), then its length squared and length, its inverse.
    l: [[f64; BLOCK]; 3],
    dist: [f64; BLOCK],
    inv_d: [f64; BLOCK],
    sum_r: [f64; BLOCK],
    ri: [f64; BLOCK],
    rj: [f64; BLOCK],
    /// v_j − v_i (m/s), ω_i, ω_j (rad/s).
    dv: [[f64; BLOCK]; 3],
    wi: [[f64; BLOCK]; 3],
    wj: [[f64; BLOCK]; 3],
}

/// Per lane of a block: the force on j (N), its torque factor F × n (N) and magnitude (N), and
/// whether it is finite.
struct Forces {
    f: [[f64; BLOCK]; 3],
    m: [[f64; BLOCK]; 3],
    len: [f64; BLOCK],
    finite: [bool; BLOCK],
}

impl Forces {
    /// Contact forces on j, F = f_n n + F_t, their torque factors F × n and magnitudes |F|, of
    /// the block's lanes.
    #[inline(always)]
    fn compute(&mut self, lanes: &Lanes, res: &LaneOut) {
        let o = self;
        let m = lanes.len.min(BLOCK);
        for c in 0..m {
            let (nx, ny, nz) = (lanes.n[0][c], lanes.n[1][c], lanes.n[2][c]);
            let fnt = res.fn_total[c];
            let fx = nx * fnt + res.ft[0][c];
            let fy = ny * fnt + res.ft[1][c];
            let fz = nz * fnt + res.ft[2][c];
            o.f[0][c] = fx;
            o.f[1][c] = fy;
            o.f[2][c] = fz;
            o.m[0][c] = fy * nz - ny * fz;
            o.m[1][c] = fz * nx - nz * fx;
            o.m[2][c] = fx * ny - nx * fy;
            o.len[c] = (fx * fx + fy * fy + fz * fz).sqrt();
            o.finite[c] = fx.is_finite() & fy.is_finite() & fz.is_finite();
        }
    }
}

impl Default for Forces {
    fn default() -> Forces {
        Forces {
            f: [[0.0; BLOCK]; 3],
            m: [[0.0; BLOCK]; 3],
            len: [0.0; BLOCK],
            finite: [false; BLOCK],
        }
    }
}

thread_local! {
    /// Each thread's block scratch for [`pair_forces`].
    static BLOCKS: std::cell::RefCell<Box<Blocks>> = std::cell::RefCell::new(Box::default());
}

/// The scratch of the stages of one block of [`pair_forces`].
struct Blocks {
    g: Gather,
    /// Pairs of the block (offsets in it) apart now that touched at the last step.
    apart: [u16; BLOCK],
    lanes: Lanes,
    res: LaneOut,
    fm: Forces,
}

impl Default for Blocks {
    fn default() -> Blocks {
        Blocks {
            g: Gather::default(),
            apart: [0; BLOCK],
            lanes: Lanes::default(),
            res: LaneOut::default(),
            fm: Forces::default(),
        }
    }
}

impl Default for Gather {
    fn default() -> Gather {
        Gather {
            pair: [0; BLOCK],
            l: [[0.0; BLOCK]; 3],
            dist: [0.0; BLOCK],
            inv_d: [0.0; BLOCK],
            sum_r: [0.0; BLOCK],
            ri: [0.0; BLOCK],
            rj: [0.0; BLOCK],
            dv: [[0.0; BLOCK]; 3],
            wi: [[0.0; BLOCK]; 3],
            wj: [[0.0; BLOCK]; 3],
        }
    }
}

impl Gather {
    /// Loads the velocities of the first `m` lanes' particles, and their effective masses into
    /// `lanes` if `mass` is given (else zero).
    #[inline(always)]
    fn gather(
        &mut self,
        lanes: &mut Lanes,
        m: usize,
        pairs: &[Pair],
        p: &Particles,
        mass: Option<&[f64]>,
        rotation: bool,
    ) {
        let m = m.min(BLOCK);
        for c in 0..m {
            let pair = &pairs[self.pair[c]];
            let (i, j) = (pair.i as usize, pair.j as usize);
            (lanes.m_star[c], lanes.i_roll[c]) = match mass {
                Some(mass) => {
                    let (mi, mj) = (mass[i], mass[j]);
                    let ir = crate::law::rolling_inertia(self.ri[c], self.rj[c], mi, mj);
                    (mi * mj / (mi + mj), ir)
                }
                None => (0.0, 0.0),
            };
            let dv = p.vel[j] - p.vel[i];
            self.dv[0][c] = dv.x;
            self.dv[1][c] = dv.y;
            self.dv[2][c] = dv.z;
            if rotation {
                let (wi, wj) = (p.spin[i], p.spin[j]);
                self.wi[0][c] = wi.x;
                self.wi[1][c] = wi.y;
                self.wi[2][c] = wi.z;
                self.wj[0][c] = wj.x;
                self.wj[1][c] = wj.y;
                self.wj[2][c] = wj.z;
            }
        }
    }

    /// Normals, overlaps and relative motion of the first `lanes.len` lanes, several contacts per
    /// instruction; each lane sees the operations of glam's vector code in the same order.
    #[inline(always)]
    fn kinematics<const ROT: bool, const ROLL: bool>(
        &mut self,
        lanes: &mut Lanes,
        lg: &DMat3,
        dt: f64,
    ) {
        let m = lanes.len.min(BLOCK);
        for c in 0..m {
            self.dist[c] = self.dist[c].sqrt();
            self.inv_d[c] = 1.0 / self.dist[c];
        }
        let (gx, gy, gz) = (lg.x_axis, lg.y_axis, lg.z_axis);
        for c in 0..m {
            let (lx, ly, lz) = (self.l[0][c], self.l[1][c], self.l[2][c]);
            let inv = self.inv_d[c];
            let (nx, ny, nz) = (lx * inv, ly * inv, lz * inv);
            let overlap = self.sum_r[c] - self.dist[c];
            // v_j − v_i + L l, L l summed column by column as glam does.
            let mut vx = self.dv[0][c] + (gx.x * lx + gy.x * ly + gz.x * lz);
            let mut vy = self.dv[1][c] + (gx.y * lx + gy.y * ly + gz.y * lz);
            let mut vz = self.dv[2][c] + (gx.z * lx + gy.z * ly + gz.z * lz);
            let mut twist = 0.0;
            if ROT {
                let di = self.ri[c] - 0.5 * overlap;
                let dj = self.rj[c] - 0.5 * overlap;
                let (wix, wiy, wiz) = (self.wi[0][c], self.wi[1][c], self.wi[2][c]);
                let (wjx, wjy, wjz) = (self.wj[0][c], self.wj[1][c], self.wj[2][c]);
                let (sx, sy, sz) = (
                    wix * di + wjx * dj,
                    wiy * di + wjy * dj,
                    wiz * di + wjz * dj,
                );
                // (ω_i d_i + ω_j d_j) × n
                vx -= sy * nz - ny * sz;
                vy -= sz * nx - nz * sx;
                vz -= sx * ny - nx * sy;
                let spin_n = (wix + wjx) * nx + (wiy + wjy) * ny + (wiz + wjz) * nz;
                twist = 0.5 * spin_n * dt;
                if ROLL {
                    lanes.dw[0][c] = (wjx - wix) * dt;
                    lanes.dw[1][c] = (wjy - wiy) * dt;
                    lanes.dw[2][c] = (wjz - wiz) * dt;
                }
            } else if ROLL {
                lanes.dw[0][c] = 0.0;
                lanes.dw[1][c] = 0.0;
                lanes.dw[2][c] = 0.0;
            }
            let vn = vx * nx + vy * ny + vz * nz;
            lanes.n[0][c] = nx;
            lanes.n[1][c] = ny;
            lanes.n[2][c] = nz;
            lanes.overlap[c] = overlap;
            lanes.vn[c] = vn;
            lanes.du[0][c] = (vx - nx * vn) * dt;
            lanes.du[1][c] = (vy - ny * vn) * dt;
            lanes.du[2][c] = (vz - nz * vn) * dt;
            lanes.twist[c] = twist;
            // r_i r_j / (r_i + r_j), as PairConst::new.
            lanes.r_star[c] = self.ri[c] * self.rj[c] / self.sum_r[c];
        }
    }
}

/// A particle's share of the step's contact forces, summed in pair order by the force loop when it
/// runs on one thread ([`Target::Particles`]); one cache line each.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub(super) struct Acc {
    /// Σ of the contact forces on the particle (N).
    pub(super) f: DVec3,
    /// Σ of their torques about its centre (N m).
    pub(super) t: DVec3,
}

/// Where the force loop puts the outputs of the touching pairs.
pub(super) enum Target<'a> {
    /// One [`PairOut`] per listed pair, for the integration to sum per particle in pair order
    /// (any number of threads).
    Pairs(&'a mut [PairOut]),
    /// Summed at once onto the particles (indexed as they are), in pair order; one thread only.
    /// A particle's pairs with a smaller i come before those where it is i (the list is sorted by
    /// i, and i < j but for a pair with its own image), so each sum takes its terms in the order
    /// the integration takes them from [`Target::Pairs`]: the results are the same bit for bit,
    /// without the per-pair outputs or their gathering.
    Particles(&'a mut [Acc]),
}

/// What the block loop of [`leaf`] does with each pair's output.
trait Sink {
    /// Pair `q` (offset in the leaf) is apart now and touched at the last step.
    fn clear(&mut self, q: usize);
    /// Pair `q` (offset in the leaf), `pair`, of radii `ri`, `rj` (m), gives `o`.
    fn put(&mut self, q: usize, pair: &Pair, o: PairOut, ri: f64, rj: f64);
}

/// [`Target::Pairs`] for one leaf's pairs.
struct Outputs<'a> {
    out: &'a mut [PairOut],
    /// Written around the caches ([`STREAM_BYTES`]).
    stream: bool,
}

impl Sink for Outputs<'_> {
    #[inline(always)]
    fn clear(&mut self, q: usize) {
        self.out[q] = PairOut::default();
    }

    #[inline(always)]
    fn put(&mut self, q: usize, _: &Pair, o: PairOut, _: f64, _: f64) {
        if self.stream {
            crate::simd::stream_line(&mut self.out[q], o);
        } else {
            self.out[q] = o;
        }
    }
}

/// [`Target::Particles`]: +F on j, −F on i, each with its torque F × n times the lever arm (the
/// radius less half the overlap), as the integration sums [`PairOut`]s.
struct Scatter<'a> {
    acc: &'a mut [Acc],
}

impl Sink for Scatter<'_> {
    #[inline(always)]
    fn clear(&mut self, _: usize) {}

    #[inline(always)]
    fn put(&mut self, _: usize, pair: &Pair, o: PairOut, ri: f64, rj: f64) {
        let (i, j) = (pair.i as usize, pair.j as usize);
        if i != j {
            let a = &mut self.acc[j];
            a.f += o.f;
            a.t += o.m * (rj - o.half_overlap);
            let a = &mut self.acc[i];
            a.f -= o.f;
            a.t += o.m * (ri - o.half_overlap);
        } else {
            // A pair with its own image: −F and +F on the one particle, in that order.
            let a = &mut self.acc[i];
            a.f -= o.f;
            a.t += o.m * (ri - o.half_overlap);
            a.f += o.f;
            a.t += o.m * (ri - o.half_overlap);
        }
    }
}

/// The step's constants of the block loop of [`leaf`].
struct Step<'a, L> {
    law: &'a L,
    p: &'a Particles,
    mass: Option<&'a [f64]>,
    h: DMat3,
    lg: DMat3,
    dt: f64,
    rotation: bool,
}

/// Contact forces of all listed pairs into `target`, in blocks of [`BLOCK`] pairs (module docs);
/// laws that override [`Law::force_lanes`] work on several contacts per instruction. Each contact
/// sees the same operations in the same order as in a single loop, and the sums run in pair order
/// within each leaf of particles (the pairs `bounds[c]..bounds[c + 1]`, whose i is in leaf c)
/// into `sums[c]`, for the caller to fold along the tree of [`crate::reduce`]: so the results
/// depend neither on the blocking nor on the threads, and a process that owns whole chunks (whole
/// subtrees of leaves) can take the same sums (docs/parallel.md).
#[allow(clippy::too_many_arguments)]
pub(super) fn pair_forces<L: Law>(
    sums: &mut Vec<PairSums>,
    bounds: &[usize],
    law: &L,
    hist: &mut [L::History],
    target: Target,
    moments: &mut [DVec3],
    touched: &mut [bool],
    pairs: &[Pair],
    p: &Particles,
    mass: &[f64],
    cell: &Cell,
    dt: f64,
    rotation: bool,
) {
    let st = Step {
        law,
        p,
        mass: law.needs_mass().then_some(mass),
        h: cell.h,
        lg: cell.l,
        dt,
        rotation,
    };
    sums.resize(bounds.len().saturating_sub(1), PairSums::default());
    match target {
        Target::Pairs(out) => {
            // When the step's data do not fit in the last-level cache, the outputs are written
            // around it (read once, by the integration, after every other pair's), so that they
            // do not evict what the loop reads.
            let per_particle = std::mem::size_of::<DVec3>() * 4 + std::mem::size_of::<f64>() * 5;
            let working_set = std::mem::size_of_val(out)
                + std::mem::size_of_val(hist)
                + std::mem::size_of_val(pairs)
                + p.pos.len() * per_particle;
            let stream = working_set > STREAM_BYTES;
            let chunk = |pairs: &[Pair],
                         hist: &mut [L::History],
                         out: &mut [PairOut],
                         moments: &mut [DVec3],
                         touched: &mut [bool]| {
                let mut sink = Outputs { out, stream };
                let s = leaf(&st, pairs, hist, moments, touched, &mut sink);
                if stream {
                    crate::simd::store_fence();
                }
                s
            };
            by_chunks(bounds, pairs, hist, out, moments, touched, sums, &chunk);
        }
        Target::Particles(acc) => {
            let mut sink = Scatter { acc };
            let base = bounds[0];
            for (c, s) in sums.iter_mut().enumerate() {
                let (a, b) = (bounds[c] - base, bounds[c + 1] - base);
                *s = leaf(
                    &st,
                    &pairs[a..b],
                    &mut hist[a..b],
                    leaf_moments(moments, a, b),
                    &mut touched[a..b],
                    &mut sink,
                );
            }
        }
    }
}

/// The forces of one leaf's pairs (`pairs`, with their histories, moments and touched flags),
/// block by block, each touching pair's output into `sink`; returns the leaf's sums. The block
/// scratch is made once per thread: every stage writes the lanes it reads, so nothing passes
/// from one block to the next.
fn leaf<L: Law, S: Sink>(
    st: &Step<L>,
    pairs: &[Pair],
    hist: &mut [L::History],
    moments: &mut [DVec3],
    touched: &mut [bool],
    sink: &mut S,
) -> PairSums {
    let (p, mass, h, dt) = (st.p, st.mass, st.h, st.dt);
    BLOCKS.with_borrow_mut(|b| {
        let mut s = PairSums::default();
        let Blocks {
            g,
            apart,
            lanes,
            res,
            fm,
        } = &mut **b;
        for b0 in (0..pairs.len()).step_by(BLOCK) {
            let b1 = (b0 + BLOCK).min(pairs.len());
            // 1: branch vectors; touching pairs are listed (without branches), those that
            // touched at the last step reset. A non-finite distance counts as touching, so
            // that it is reported.
            let (mut m, mut a) = (0, 0);
            for (q, pair) in pairs[b0..b1].iter().enumerate() {
                if let Some(ahead) = pairs.get(b0 + q + AHEAD) {
                    let j = ahead.j as usize;
                    crate::simd::prefetch_value(&p.pos[j]);
                    crate::simd::prefetch_value(&p.vel[j]);
                    crate::simd::prefetch_value(&p.spin[j]);
                    crate::simd::prefetch_value(&p.radius[j]);
                    if let Some(mass) = mass {
                        crate::simd::prefetch_value(&mass[j]);
                    }
                }
                let (i, j) = (pair.i as usize, pair.j as usize);
                // Most pairs are inside the cell: skip the image shift for them.
                let mut l = p.pos[j] - p.pos[i];
                if pair.k != [0; 3] {
                    l += h * pair.image().as_dvec3();
                }
                let (ri, rj) = (p.radius[i], p.radius[j]);
                let rs = ri + rj;
                let d2 = l.length_squared();
                let sep = d2 >= rs * rs;
                g.l[0][m] = l.x;
                g.l[1][m] = l.y;
                g.l[2][m] = l.z;
                g.dist[m] = d2;
                g.sum_r[m] = rs;
                g.ri[m] = ri;
                g.rj[m] = rj;
                g.pair[m] = b0 + q;
                apart[a] = q as u16;
                m += !sep as usize;
                a += (sep & touched[b0 + q]) as usize;
                touched[b0 + q] = !sep;
            }
            for &q in &apart[..a] {
                let q = b0 + q as usize;
                hist[q] = L::History::default();
                sink.clear(q);
                if L::MOMENTS {
                    moments[q] = DVec3::ZERO;
                }
            }
            // 2: the normal, overlap and relative motion at the contact point.
            g.gather(lanes, m, pairs, p, mass, st.rotation);
            lanes.len = m;
            match (st.rotation, L::MOMENTS) {
                (true, true) => g.kinematics::<true, true>(lanes, &st.lg, dt),
                (true, false) => g.kinematics::<true, false>(lanes, &st.lg, dt),
                (false, true) => g.kinematics::<false, true>(lanes, &st.lg, dt),
                (false, false) => g.kinematics::<false, false>(lanes, &st.lg, dt),
            }
            // 3: the law.
            st.law.force_lanes(lanes, dt, &g.pair, hist, res);
            // 4: forces, torque factors and force magnitudes lane by lane; then the outputs,
            // and the sums in pair order.
            fm.compute(lanes, res);
            for c in 0..m {
                let q = g.pair[c];
                let f = DVec3::new(fm.f[0][c], fm.f[1][c], fm.f[2][c]);
                if !fm.finite[c] {
                    s.bad = s
                        .bad
                        .or(Some((p.id[pairs[q].i as usize], p.id[pairs[q].j as usize])));
                }
                let o = PairOut {
                    f,
                    m: DVec3::new(fm.m[0][c], fm.m[1][c], fm.m[2][c]),
                    half_overlap: 0.5 * lanes.overlap[c],
                };
                sink.put(q, &pairs[q], o, g.ri[c], g.rj[c]);
                let l = DVec3::new(g.l[0][c], g.l[1][c], g.l[2][c]);
                s.stress += outer(f, l);
                s.fsum += fm.len[c];
                s.contacts += 1;
                s.sliding += res.sliding[c] as usize;
                s.friction += res.friction_work[c];
                s.viscous += res.viscous_work[c];
                if L::MOMENTS {
                    moments[q] = DVec3::new(res.moment[0][c], res.moment[1][c], res.moment[2][c]);
                    s.rolling += res.rolling_work[c];
                }
            }
        }
        s
    })
}

/// The moments of the pairs `a..b`, or none for a law without moments (which keeps no moment
/// per pair).
#[inline]
fn leaf_moments(moments: &mut [DVec3], a: usize, b: usize) -> &mut [DVec3] {
    if moments.is_empty() {
        &mut []
    } else {
        &mut moments[a..b]
    }
}

/// Runs `f` on the pairs of each leaf of particles (pairs `bounds[c]..bounds[c + 1]`, offsets
/// from `bounds[0]` into the slices), each leaf's sums into `sums[c]`: in parallel by halves, at
/// most [`TASK_LEAVES`] leaves per task, so that a thread that runs out of work can take over
/// part of what is left, and a few hundred particles already keep two threads busy
/// (docs/performance.md).
#[allow(clippy::too_many_arguments)]
fn by_chunks<H: Send, F>(
    bounds: &[usize],
    pairs: &[Pair],
    hist: &mut [H],
    out: &mut [PairOut],
    moments: &mut [DVec3],
    touched: &mut [bool],
    sums: &mut [PairSums],
    f: &F,
) where
    F: Fn(&[Pair], &mut [H], &mut [PairOut], &mut [DVec3], &mut [bool]) -> PairSums + Sync,
{
    let k = sums.len();
    if k <= TASK_LEAVES {
        let base = bounds[0];
        for (c, s) in sums.iter_mut().enumerate() {
            let (a, b) = (bounds[c] - base, bounds[c + 1] - base);
            *s = f(
                &pairs[a..b],
                &mut hist[a..b],
                &mut out[a..b],
                leaf_moments(moments, a, b),
                &mut touched[a..b],
            );
        }
        return;
    }
    let mid = k / 2;
    let at = bounds[mid] - bounds[0];
    let (pl, pr) = pairs.split_at(at);
    let (hl, hr) = hist.split_at_mut(at);
    let (ol, or) = out.split_at_mut(at);
    let (ml, mr) = if moments.is_empty() {
        (&mut [][..], &mut [][..])
    } else {
        moments.split_at_mut(at)
    };
    let (tl, tr) = touched.split_at_mut(at);
    let (sl, sr) = sums.split_at_mut(mid);
    rayon::join(
        || by_chunks(&bounds[..=mid], pl, hl, ol, ml, tl, sl, f),
        || by_chunks(&bounds[mid..], pr, hr, or, mr, tr, sr, f),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::lcg;

    #[test]
    fn lane_kinematics_equal_the_vector_formulas() {
        // The lanes must give, bit for bit, what glam's vector code gives contact by contact.
        let mut seed = 3u64;
        let mut r = || lcg(&mut seed);
        for trial in 0..200 {
            let lg = DMat3::from_cols_array(&std::array::from_fn(|_| 10.0 * r()));
            let dt = 1e-7 * (1.0 + r());
            let m = 1 + trial % BLOCK;
            let mut g = Gather::default();
            let mut lanes = Lanes {
                len: m,
                ..Lanes::default()
            };
            let mut input = Vec::new();
            for c in 0..m {
                let l = DVec3::new(r(), r(), r()) * 2.5e-3;
                let (ri, rj) = (5e-4 * (1.5 + r()), 7.5e-4 * (1.5 + r()));
                let sum_r = ri + rj;
                let dv = DVec3::new(r(), r(), r()) * 1e-2;
                let (wi, wj) = (DVec3::new(r(), r(), r()), DVec3::new(r(), r(), r()) * 30.0);
                for a in 0..3 {
                    g.l[a][c] = l[a];
                    g.dv[a][c] = dv[a];
                    g.wi[a][c] = wi[a];
                    g.wj[a][c] = wj[a];
                }
                g.dist[c] = l.length_squared();
                g.sum_r[c] = sum_r;
                g.ri[c] = ri;
                g.rj[c] = rj;
                input.push((l, g.sum_r[c], ri, rj, dv, wi, wj));
            }
            let rot = trial % 2 == 0;
            if rot {
                g.kinematics::<true, true>(&mut lanes, &lg, dt);
            } else {
                g.kinematics::<false, true>(&mut lanes, &lg, dt);
            }
            for (c, &(l, sum_r, ri, rj, dv, wi, wj)) in input.iter().enumerate() {
                let d = l.length_squared().sqrt();
                let n = l * (1.0 / d);
                let overlap = sum_r - d;
                let (di, dj) = (ri - 0.5 * overlap, rj - 0.5 * overlap);
                let mut vrel = dv + lg * l;
                let mut twist = 0.0;
                if rot {
                    vrel -= (wi * di + wj * dj).cross(n);
                    twist = 0.5 * (wi + wj).dot(n) * dt;
                }
                let vn = vrel.dot(n);
                let du = (vrel - n * vn) * dt;
                let k = lanes.kinematics(c, dt);
                let got = [k.normal, k.du_t].map(|v| v.to_array().map(f64::to_bits));
                let want = [n, du].map(|v| v.to_array().map(f64::to_bits));
                assert_eq!(got, want, "trial {trial}, lane {c}");
                assert_eq!(k.overlap.to_bits(), overlap.to_bits());
                assert_eq!((-k.overlap_rate).to_bits(), vn.to_bits());
                assert_eq!(lanes.twist[c].to_bits(), twist.to_bits());
                let dw = if rot { (wj - wi) * dt } else { DVec3::ZERO };
                assert_eq!(k.dw.to_array(), dw.to_array());
                // R* as the pair constants have it.
                let want = crate::law::PairConst::new(ri, rj, 1.0, 1.0).r_star;
                assert_eq!(lanes.consts(c).r_star.to_bits(), want.to_bits());
            }
        }
    }
}
