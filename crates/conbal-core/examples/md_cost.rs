//! Cost of one `mindlin-deresiewicz` call against the number of cells M: two 1 mm glass beads at
//! N = 1 N, a sinusoidal tangential path of amplitude δs/2 (cells slip and stick in turn),
//! 200,000 calls per M; prints ns per call (median of five runs). The cost column of the
//! convergence table in `md.rs`.
//!
//! `cargo run --release -p conbal-core --example md_cost`

use conbal_core::glam::DVec3;
use conbal_core::law::{Kinematics, Law, PairConst};
use conbal_core::material::Material;
use conbal_core::md::{MdHistory, MdLaw};

fn main() {
    let m = Material::GLASS_BEADS;
    let c = PairConst::new(1e-3, 1e-3, 1.0, 1.0);
    let n = 1.0;
    let d = (3.0 * n / (4.0 * m.e_star() * c.r_star.sqrt())).powf(2.0 / 3.0);
    let a = (c.r_star * d).sqrt();
    let ds = 3.0 * 0.32 * n / (16.0 * m.g_star() * a);
    let steps = 200_000;
    println!("| cells M | ns per call |");
    for cells in [8, 16, 32, 64, 128] {
        let mut law = MdLaw::new(m.e_star(), m.g_star(), 0.32, 0.0);
        law.cells = cells;
        let mut times = Vec::new();
        for _ in 0..5 {
            let mut h = MdHistory::default();
            let mut last = 0.0;
            let mut sum = 0.0;
            let t = std::time::Instant::now();
            for i in 0..steps {
                let x = 0.5 * ds * (i as f64 * 0.01).sin();
                let k = Kinematics {
                    overlap: d,
                    overlap_rate: 0.0,
                    du_t: DVec3::new(x - last, 0.0, 0.0),
                    normal: DVec3::Z,
                    dt: 1.0,
                };
                last = x;
                sum += law.force(&c, &k, &mut h).ft.x;
            }
            times.push(t.elapsed().as_secs_f64() * 1e9 / steps as f64);
            std::hint::black_box(sum);
        }
        times.sort_by(f64::total_cmp);
        println!("| {cells} | {:.0} |", times[2]);
    }
}
