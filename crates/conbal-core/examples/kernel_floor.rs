//! The kernel floor of `hertz-mindlin`: the law alone over a stored contact list, through its
//! lane kernel (`Law::force_lanes`, the code the engine's force loop calls), with none of the
//! step around it (no neighbour list, no gathering of positions, no forces summed onto
//! particles, no integration). 15,700 contacts (the 8000-sphere benchmark's count) of glass beads
//! with radii 0.5 and 0.75 mm at overlaps of 1e-4 to 1e-3 of R*, random normals, tangential
//! increments that make about a third of them slide; each "step" runs every block once, their
//! kinematics kept in 64-contact blocks as the engine's force loop holds them. Median of five
//! runs of 900 steps, ns per contact-step: the limit a whole step's cost is compared with in
//! docs/performance.md.
//!
//! `cargo run --release -p conbal-core --example kernel_floor`

use conbal_core::law::{hertz_mindlin, LaneOut, Lanes, Law, SpringHistory, BLOCK};
use conbal_core::material::{r_star, Material};

/// A small generator of test data (xorshift64*), uniform in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn main() {
    let contacts: usize = 15_700;
    let law = hertz_mindlin(&Material::GLASS_BEADS, 0.32, 0.0);
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let blocks: Vec<(Lanes, [usize; BLOCK])> = (0..contacts.div_ceil(BLOCK))
        .map(|b| {
            let mut k = Lanes {
                len: BLOCK.min(contacts - b * BLOCK),
                ..Lanes::default()
            };
            let mut pair = [0; BLOCK];
            for (c, p) in pair.iter_mut().enumerate().take(k.len) {
                let (ri, rj) = (
                    [0.5e-3, 0.75e-3][(rng.next() * 2.0) as usize],
                    [0.5e-3, 0.75e-3][(rng.next() * 2.0) as usize],
                );
                k.r_star[c] = r_star(ri, rj);
                k.overlap[c] = k.r_star[c] * (1e-4 + 9e-4 * rng.next());
                // A random unit normal and a tangential increment perpendicular to it.
                let z = 2.0 * rng.next() - 1.0;
                let ph = std::f64::consts::TAU * rng.next();
                let s = (1.0 - z * z).sqrt();
                let n = [s * ph.cos(), s * ph.sin(), z];
                let e = if n[0].abs() < 0.9 {
                    [1.0, 0.0, 0.0]
                } else {
                    [0.0, 1.0, 0.0]
                };
                let d = n[0] * e[0] + n[1] * e[1] + n[2] * e[2];
                let t = [e[0] - d * n[0], e[1] - d * n[1], e[2] - d * n[2]];
                let amp = 2e-9 * rng.next();
                for a in 0..3 {
                    k.n[a][c] = n[a];
                    k.du[a][c] = amp * t[a];
                }
                k.vn[c] = 1e-4 * (rng.next() - 0.5);
                *p = b * BLOCK + c;
            }
            (k, pair)
        })
        .collect();
    let dt = 1.258e-7;
    let steps = 900;
    let mut times = Vec::new();
    let mut check = 0.0;
    for _ in 0..5 {
        let mut hist = vec![SpringHistory::default(); contacts];
        let mut out = LaneOut::default();
        let t0 = std::time::Instant::now();
        for _ in 0..steps {
            for (k, pair) in &blocks {
                law.force_lanes(k, dt, pair, &mut hist, &mut out);
                check += out.fn_total[0] + out.ft[0][0];
            }
        }
        times.push(t0.elapsed().as_secs_f64() * 1e9 / (steps * contacts) as f64);
    }
    std::hint::black_box(check);
    times.sort_by(f64::total_cmp);
    println!(
        "hertz-mindlin lane kernel over {contacts} stored contacts: {:.1} ns per contact-step \
         (median of 5 × {steps} steps; {:.1}–{:.1})",
        times[2], times[0], times[4]
    );
}
