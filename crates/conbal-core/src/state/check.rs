//! Structural validation of a state read from outside (a checkpoint): every length agrees, every
//! index is in range, every number the engine will compute with is finite and in its domain. A
//! state that passes can be stepped, measured and drawn without an out-of-range index or a
//! non-finite start; one that fails names the first thing that is wrong.

use super::World;
use crate::law::{ContactLaw, Law, SpringHistory};
use glam::{DMat3, DVec3};

/// What is wrong with a state.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidState(pub String);

fn fail(msg: String) -> Result<(), InvalidState> {
    Err(InvalidState(msg))
}

/// A positive, finite number.
fn positive(x: f64) -> bool {
    x > 0.0 && x.is_finite()
}

fn finite3(v: DVec3) -> bool {
    v.is_finite()
}

fn finite_m(m: &DMat3) -> bool {
    m.is_finite()
}

impl World {
    /// Checks the structure of the state (see the module docs).
    pub fn check(&self) -> Result<(), InvalidState> {
        self.check_particles()?;
        self.check_cell_and_pairs()?;
        self.check_law()?;
        self.check_scalars()
    }

    /// Every per-particle array of the particles' length, each value finite and in its domain,
    /// each label once.
    fn check_particles(&self) -> Result<(), InvalidState> {
        let p = &self.particles;
        let n = p.len();
        if n == 0 {
            return fail("no particles".into());
        }
        for (what, len) in [
            ("velocities", p.vel.len()),
            ("spins", p.spin.len()),
            ("radii", p.radius.len()),
            ("labels", p.id.len()),
            ("masses", self.mass.len()),
            ("inertias", self.inertia.len()),
            ("displacements since the last rebuild", self.nb.disp.len()),
        ] {
            if len != n {
                return fail(format!("{len} {what} for {n} particles"));
            }
        }
        // A part's labels run over the whole world's (their uniqueness is checked as the part is
        // read, across the ranks).
        let labels = self.ranks.total(n) as usize;
        let mut seen = vec![false; if labels == n { n } else { 0 }];
        for i in 0..n {
            if !(finite3(p.pos[i]) && finite3(p.vel[i]) && finite3(p.spin[i])) {
                return fail(format!("particle {i}: a non-finite position or velocity"));
            }
            if !positive(p.radius[i]) {
                return fail(format!("particle {i}: radius {}", p.radius[i]));
            }
            if !(positive(self.mass[i]) && positive(self.inertia[i])) {
                return fail(format!("particle {i}: a mass or inertia not positive"));
            }
            let id = p.id[i] as usize;
            if id >= labels || seen.get(id).copied().unwrap_or(false) {
                return fail(format!(
                    "particle {i}: label {id} (labels must be 0..{labels}, each once)"
                ));
            }
            if let Some(s) = seen.get_mut(id) {
                *s = true;
            }
            if !finite3(self.nb.disp[i]) {
                return fail(format!("particle {i}: a non-finite displacement"));
            }
        }
        Ok(())
    }

    /// The cell's matrices invertible, the pair list sorted and in range, one history per pair.
    fn check_cell_and_pairs(&self) -> Result<(), InvalidState> {
        let n = self.particles.len();
        let c = &self.cell;
        let det = c.h.determinant();
        if !(finite_m(&c.h) && finite_m(&c.l) && positive(det)) {
            return fail(format!("cell matrix H with determinant {det}"));
        }
        if !(c.thickness.is_finite() && c.thickness >= 0.0) {
            return fail(format!("monolayer thickness {}", c.thickness));
        }
        if !(finite_m(&self.nb.h_ref) && positive(self.nb.h_ref.determinant())) {
            return fail("cell matrix at the last rebuild not invertible".into());
        }
        let pairs = &self.nb.pairs;
        for (k, q) in pairs.iter().enumerate() {
            if q.i as usize >= n || q.j as usize >= n || q.i > q.j {
                return fail(format!("pair {k}: particles {} and {} of {n}", q.i, q.j));
            }
            if k > 0 && pairs[k - 1] >= *q {
                return fail(format!("pair {k}: the pair list is not sorted"));
            }
        }
        if self.law.len() != pairs.len() {
            return fail(format!(
                "{} contact histories for {} listed pairs",
                self.law.len(),
                pairs.len()
            ));
        }
        Ok(())
    }

    /// The law's parameters in their domains and every history consistent.
    fn check_law(&self) -> Result<(), InvalidState> {
        let spring_law_ok = |law: &crate::law::SpringLaw| -> Result<(), InvalidState> {
            if law.friction >= 0.0 && law.friction.is_finite() {
                Ok(())
            } else {
                fail(format!("friction {}", law.friction))
            }
        };
        let md_law_ok = |law: &crate::law::MdLaw| -> Result<(), InvalidState> {
            let friction_ok = law.friction >= 0.0 && law.friction.is_finite();
            if friction_ok && crate::law::mindlin_deresiewicz::cells_allowed(law.cells) {
                Ok(())
            } else {
                fail(format!(
                    "mindlin-deresiewicz law with friction {} and {} cells",
                    law.friction(),
                    law.cells
                ))
            }
        };
        let bad_history = |k: Option<usize>| match k {
            Some(k) => fail(format!("contact history {k}: inconsistent or not finite")),
            None => Ok(()),
        };
        match &self.law {
            ContactLaw::Spring { law, hist } => {
                spring_law_ok(law)?;
                bad_history(hist.iter().position(|h| !spring_ok(h)))?;
            }
            ContactLaw::Md { law, hist } => {
                md_law_ok(law)?;
                bad_history(hist.iter().position(|h| !h.is_consistent(law.cells)))?;
            }
            ContactLaw::SpringRolling { law, hist } => {
                spring_law_ok(&law.base)?;
                resistance_ok(&law.resistance).or_else(fail)?;
                bad_history(
                    hist.iter()
                        .position(|h| !(spring_ok(&h.base) && moments_ok(&h.moments))),
                )?;
            }
            ContactLaw::MdRolling { law, hist } => {
                md_law_ok(&law.base)?;
                resistance_ok(&law.resistance).or_else(fail)?;
                bad_history(hist.iter().position(|h| {
                    !(h.base.is_consistent(law.base.cells) && moments_ok(&h.moments))
                }))?;
            }
        }
        Ok(())
    }

    /// Time, strain, stress, servo memory and energies finite.
    fn check_scalars(&self) -> Result<(), InvalidState> {
        for (what, v) in [
            ("time step", self.dt),
            ("previous time step", self.dt_prev),
            ("time", self.time),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return fail(format!("{what} {v}"));
            }
        }
        if !positive(self.dt) {
            return fail(format!("time step {}", self.dt));
        }
        if !finite_m(&self.strain) || !finite_m(&self.measures.stress) {
            return fail("a non-finite strain or stress".into());
        }
        if !self.servo.is_finite() {
            return fail("a non-finite servo error sum".into());
        }
        let e = &self.energy;
        if ![
            e.boundary_work,
            e.friction,
            e.local_damping,
            e.viscous,
            e.kinetic,
        ]
        .iter()
        .all(|x| x.is_finite())
        {
            return fail("a non-finite energy".into());
        }
        Ok(())
    }
}

fn moments_ok(m: &crate::law::Moments) -> bool {
    m.rolling.is_finite() && m.twisting.is_finite()
}

/// Checks the parameters of a rolling slot (finite, non-negative, stiffness factors positive).
fn resistance_ok(r: &crate::law::Resistance) -> Result<(), String> {
    let nonneg = [r.rolling, r.rolling_damping, r.twisting];
    let pos = [r.rolling_stiffness, r.twisting_stiffness];
    if nonneg.iter().all(|x| *x >= 0.0 && x.is_finite())
        && pos.iter().all(|x| *x > 0.0 && x.is_finite())
    {
        Ok(())
    } else {
        Err(format!("rolling resistance {r:?}"))
    }
}

fn spring_ok(h: &SpringHistory) -> bool {
    h.ft.is_finite() && h.fn_el.is_finite()
}
