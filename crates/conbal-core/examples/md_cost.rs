//! Cost of one `mindlin-deresiewicz` call: two 1 mm glass beads at N = 1 N, 200,000 calls per
//! row, median of five runs. A sine along one axis of amplitude δs/2 (springs slip and stick in
//! turn) runs on the exact line; a circle of radius δs/2 in the tangent plane runs on the grid,
//! for each number of cells M. The cost column of the studies in docs/contact-law.md. Last, the
//! floor of the grid's work: the four-lanes pass alone over 32 cells that all slip on their limit
//! (a contact in full sliding) and over 32 fixed cells that all stick, ns per cell
//! (docs/performance.md).
//!
//! `cargo run --release -p conbal-core --example md_cost`

use conbal_core::glam::DVec3;
use conbal_core::law::mindlin_deresiewicz::{MdHistory, MdLaw};
use conbal_core::law::{Kinematics, Law, PairConst};
use conbal_core::material::Material;
use conbal_core::simd::{to_direction, WordPass, WordSums};

/// Median ns per cell of the vector pass over 32 cells, on their limit and all slipping (the
/// divisions and roots every slipping cell needs) or fixed and all sticking, without the rest of
/// a call.
fn pass_floor(slipping: bool) -> f64 {
    let cells = 32;
    let d = 1e-6;
    let lambda = 0.25;
    // Slipping: every cell on its limit along (0.6, 0.8), the increment along it. Sticking: every
    // cell fixed at zero, the increment a millionth of the smallest limit.
    let e = [0.6, 0.8];
    let scale = if slipping { 1e-4 } else { 1e-9 };
    let p = WordPass {
        du: [scale * lambda * d * e[0], scale * lambda * d * e[1]],
        shift: [0.0; 2],
        enc: [0.0; 2],
        q: 1.5 * lambda * d / 32767.0,
        inv_q: 32767.0 / (1.5 * lambda * d),
        lambda,
        d,
        d_old: d,
        c3: d / (3.0 * (cells * cells) as f64),
        fold: false,
    };
    let reps = 200_000;
    let mut times = Vec::new();
    for _ in 0..5 {
        let (word, bits) = if slipping {
            (to_direction(e, 1.0), u64::MAX)
        } else {
            (0, 0)
        };
        let mut words = vec![word; cells];
        let mut mask = vec![bits; 1];
        let mut sum = 0.0;
        let t = std::time::Instant::now();
        for _ in 0..reps {
            let mut s = WordSums::default();
            let k = p.run(&mut words, &mut mask, 0, cells, &mut s);
            sum += s.tx[0] + k as f64;
        }
        times.push(t.elapsed().as_secs_f64() * 1e9 / (reps * cells) as f64);
        std::hint::black_box(sum);
    }
    times.sort_by(f64::total_cmp);
    times[2]
}

/// Median ns per call of `law` along `path(i)` (the tangential position at call i).
fn cost(law: &MdLaw, c: &PairConst, d: f64, path: impl Fn(f64) -> [f64; 2]) -> f64 {
    let steps = 200_000;
    let mut times = Vec::new();
    for _ in 0..5 {
        let mut h = MdHistory::default();
        let mut last = [0.0; 2];
        let mut sum = 0.0;
        let t = std::time::Instant::now();
        for i in 0..steps {
            let x = path(i as f64 * 0.01);
            let k = Kinematics {
                overlap: d,
                overlap_rate: 0.0,
                du_t: DVec3::new(x[0] - last[0], x[1] - last[1], 0.0),
                normal: DVec3::Z,
                dw: DVec3::ZERO,
                dt: 1.0,
            };
            last = x;
            sum += law.force(c, &k, &mut h).ft.x;
        }
        times.push(t.elapsed().as_secs_f64() * 1e9 / steps as f64);
        std::hint::black_box(sum);
    }
    times.sort_by(f64::total_cmp);
    times[2]
}

fn main() {
    let m = Material::GLASS_BEADS;
    let c = PairConst::new(1e-3, 1e-3, 1.0, 1.0);
    let n = 1.0;
    let d = (3.0 * n / (4.0 * m.e_star() * c.r_star.sqrt())).powf(2.0 / 3.0);
    let a = (c.r_star * d).sqrt();
    let ds = 3.0 * 0.32 * n / (16.0 * m.g_star() * a);
    let law = MdLaw::new(m.e_star(), m.g_star(), 0.32, 0.0);
    let line = cost(&law, &c, d, |ph| [0.5 * ds * ph.sin(), 0.0]);
    println!("line (sine): {line:.0} ns per call");
    println!("| cells M | circle: ns per call |");
    for cells in [16, 32, 64, 128] {
        let mut law = law;
        law.cells = cells;
        let t = cost(&law, &c, d, |ph| {
            [0.5 * ds * ph.sin(), 0.5 * ds * (1.0 - ph.cos())]
        });
        println!("| {cells} | {t:.0} |");
    }
    println!(
        "pass floor (32 cells, all slipping): {:.2} ns per cell",
        pass_floor(true)
    );
    println!(
        "pass floor (32 cells, all sticking): {:.2} ns per cell",
        pass_floor(false)
    );
}
