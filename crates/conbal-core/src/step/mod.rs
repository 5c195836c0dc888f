//! The step pipeline: [`Pipeline::step`] advances a [`World`] by one explicit time step, as the list
//! of its stages, each in its own module with its own scratch:
//!
//! 1. [`crate::dist::rebuild`]: the neighbour list when the skin has been used up (lattice
//!    reduction, Morton renumbering, the pure search, history carry-over; on one rank or several);
//! 2. [`retune`]: the time step and the servo stiffnesses from the current contacts;
//! 3. [`accumulate`]: the per-particle views of the pair list (with the list);
//! 4. [`forces`]: kinematics, the contact law and the forces of every pair, and the stress;
//! 5. the controller sets the cell's velocity gradient L from the stress ([`crate::control`]);
//! 6. [`integrate`]: per-particle sums in a fixed order and central-difference integration;
//! 7. the cell deforms, the strain and the energy account advance, the skin is checked.
//!
//! Forces are computed in parallel into a pair-indexed array and summed per particle in a fixed
//! order (on one thread the force loop adds them onto the particles in that same order itself,
//! [`forces::Target`]), and every reduction uses fixed chunks, so results are bit-identical
//! whatever the number of threads. Nothing allocates per step: the scratch grows with the pair
//! list only.

mod accumulate;
mod forces;
mod integrate;
mod retune;

use crate::law::with_law;
use crate::math::{ddot, sym};
use crate::state::World;
use accumulate::Csr;
use forces::{pair_forces, Acc, PairOut, PairSums, Target};
use glam::DMat3;
use integrate::{BodySums, Integrator};
use retune::Retune;

/// Error raised by a step.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// The histories and the pair list differ in length (a corrupted state).
    #[error(
        "the state has {histories} contact histories for {pairs} listed pairs (corrupted state)"
    )]
    Inconsistent {
        /// Histories held.
        histories: usize,
        /// Pairs listed.
        pairs: usize,
    },
    /// A force became NaN or infinite.
    #[error(
        "non-finite contact force between particles {i} and {j} (input labels) at step {step}"
    )]
    NonFinite {
        /// First particle (input label).
        i: u32,
        /// Second particle (input label).
        j: u32,
        /// Step.
        step: u64,
    },
    /// The cell's velocity gradient or volume stopped being finite and positive: the stress
    /// control lost hold of the cell.
    #[error(
        "the periodic cell {what} at step {step}: the stress control lost hold of the cell \
         (a stress target the packing cannot reach, or a rate too high for it)"
    )]
    Cell {
        /// What went wrong.
        what: &'static str,
        /// The step.
        step: u64,
    },
    /// A particle moved more than half the Verlet skin in one step: the run is blowing up, and
    /// contacts could be missed.
    #[error(
        "particle {label} (input label) moved {moved:.3e} m in one step at step {step}, more than \
         half the Verlet skin ({limit:.3e} m): the run is unstable (a time step too large for the \
         contact stiffness, or a load the packing cannot carry)"
    )]
    Runaway {
        /// The particle.
        label: u32,
        /// Its displacement in the step (m).
        moved: f64,
        /// Half the skin (m).
        limit: f64,
        /// The step.
        step: u64,
    },
}

/// Scratch of the force stage: per-pair outputs and contact flags, per-chunk sums.
#[derive(Default)]
struct ForceScratch {
    /// Per listed pair: the force on j, its torque factor and half the overlap (empty when the
    /// force loop sums onto the particles itself).
    out: Vec<PairOut>,
    /// Per particle: its force and torque, summed by the force loop on one thread (else empty;
    /// zero between steps).
    acc: Vec<Acc>,
    /// The force loop has summed into `acc` since the integration last emptied it.
    acc_dirty: bool,
    /// Per listed pair: the rolling and twisting moment on j (N m); empty for laws without.
    moments: Vec<glam::DVec3>,
    /// Per listed pair: it touched at the last step (its history and output may be non-zero).
    /// Pairs apart at two steps in a row are not written again (nor their histories read).
    touched: Vec<bool>,
    /// Per chunk of particles: where its pairs (those whose i is in it) start, and the pair
    /// count last (rebuilt with the list).
    bounds: Vec<usize>,
    /// Per chunk of particles: the sums of its pairs.
    sums: Vec<PairSums>,
}

/// Wall time spent in each stage of the pipeline (s), summed over the steps since it was made
/// or reset: where the cost of a step goes (`conbal bench` prints it).
#[derive(Clone, Copy, Debug, Default)]
pub struct Profile {
    /// Neighbour-list rebuilds (renumbering, search, history carry-over).
    pub rebuild: f64,
    /// Time-step and servo-stiffness re-estimates.
    pub retune: f64,
    /// Per-pair and per-particle scratch after a rebuild.
    pub prepare: f64,
    /// Kinematics, contact law and forces of every pair, and the stress.
    pub forces: f64,
    /// Per-particle sums and the integration.
    pub integrate: f64,
    /// The controller, the cell's motion and the step's bookkeeping.
    pub finish: f64,
    /// Steps timed.
    pub steps: u64,
    /// Contacts summed over the steps timed (contact-steps), for the cost per contact-step.
    pub contact_steps: u64,
}

impl Profile {
    /// The total (s).
    pub fn total(&self) -> f64 {
        self.rebuild + self.retune + self.prepare + self.forces + self.integrate + self.finish
    }

    /// Wall time per contact-step (µs) of the steps timed; `None` before the first contact.
    pub fn us_per_contact_step(&self) -> Option<f64> {
        (self.contact_steps > 0).then(|| 1e6 * self.total() / self.contact_steps as f64)
    }
}

impl ForceScratch {
    /// Frees the per-pair buffers (made again by the next step's preparation).
    fn release(&mut self) {
        self.out = Vec::new();
        self.acc = Vec::new();
        self.acc_dirty = false;
        self.moments = Vec::new();
        self.touched = Vec::new();
    }
}

/// Scratch buffers for stepping a [`World`]; holds no state that affects results.
#[derive(Default)]
pub struct Pipeline {
    /// Where the time of the steps went.
    pub profile: Profile,
    rebuild: crate::dist::rebuild::Scratch,
    retune: Retune,
    csr: Csr,
    forces: ForceScratch,
    integrator: Integrator,
    /// The (rebuild count, pair count) the per-pair scratch was built for.
    built_for: Option<(u64, usize)>,
    /// Largest radius (m), for the skin criterion.
    r_max: f64,
    /// The world's step count and rebuild count after the last step of this pipeline, if any.
    next_step: Option<(u64, u64)>,
}

impl Pipeline {
    /// A pipeline with empty scratch.
    pub fn new() -> Pipeline {
        Pipeline::default()
    }

    /// Rebuilds the neighbour list of `w` now (a step rebuilds it itself when the skin has been
    /// used up), carrying over the history of every pair that stays listed.
    pub fn rebuild(&mut self, w: &mut World) {
        crate::dist::rebuild::rebuild(w, &mut self.rebuild);
    }

    /// Advances the world by one step (the stages of the module docs).
    pub fn step(&mut self, w: &mut World) -> Result<(), StepError> {
        let mut clock = std::time::Instant::now();
        let mut lap = |slot: &mut f64| {
            let now = std::time::Instant::now();
            *slot += (now - clock).as_secs_f64();
            clock = now;
        };
        let rebuilt = w.nb.pending;
        if rebuilt {
            // The per-pair scratch is made again for the new list: free it first, so that the
            // rebuild's own buffers do not come on top of it (at 10⁶ particles, 260 MB).
            self.forces.release();
            crate::dist::rebuild::rebuild(w, &mut self.rebuild);
        }
        lap(&mut self.profile.rebuild);
        if rebuilt || w.step.is_multiple_of(w.params.dynamics.retune_every.max(1)) {
            w.retune_with(&mut self.retune);
        }
        lap(&mut self.profile.retune);
        self.prepare(w, rebuilt)?;
        lap(&mut self.profile.prepare);
        let sums = self.forces(w)?;
        lap(&mut self.profile.forces);
        // The controller sets L for the motion of this step, from the stress at t.
        let l = w.control.velocity_gradient(
            w.dim(),
            &w.measures.stress,
            &w.measures.stiffness,
            w.dt,
            &mut w.servo,
        );
        if !l.is_finite() {
            return Err(StepError::Cell {
                what: "velocity gradient became non-finite",
                step: w.step,
            });
        }
        // The cell after this step must keep a positive, finite volume; checked before anything
        // moves, so that the state at the stop is still a valid one.
        let mut next = w.cell.clone();
        next.l = l;
        next.advance(w.dt);
        let v = next.volume();
        if !(v > 0.0 && v.is_finite()) {
            return Err(StepError::Cell {
                what: "volume would no longer be positive and finite",
                step: w.step,
            });
        }
        w.cell.l = l;
        lap(&mut self.profile.finish);
        let body = self.integrator.run(
            w,
            &self.csr,
            &self.forces.out,
            &mut self.forces.acc,
            &self.forces.moments,
        );
        self.forces.acc_dirty = false;
        // A part's ghosts take their owners' new state at once: the outputs between two steps
        // see every pair as one process does, and the next step (and its rebuild) starts from it.
        w.ranks.update_ghosts(&mut w.particles);
        lap(&mut self.profile.integrate);
        self.finish(w, &sums, &body, l);
        lap(&mut self.profile.finish);
        self.profile.steps += 1;
        self.profile.contact_steps += sums.contacts as u64;
        let (moved2, label) = body.fastest;
        let limit = 0.5 * w.params.dynamics.skin;
        if moved2.is_nan() || moved2.sqrt() > limit {
            return Err(StepError::Runaway {
                label,
                moved: moved2.sqrt(),
                limit,
                step: w.step,
            });
        }
        Ok(())
    }

    /// Makes the per-pair and per-particle scratch fit the world's pair list.
    fn prepare(&mut self, w: &World, rebuilt: bool) -> Result<(), StepError> {
        let pairs = w.nb.pairs.len();
        if w.law.len() != pairs {
            return Err(StepError::Inconsistent {
                histories: w.law.len(),
                pairs,
            });
        }
        let key = (w.nb.rebuilds, pairs);
        if self.built_for != Some(key) {
            self.csr.build(w);
            // The pairs of each owned leaf of particles, between those whose first particle is
            // a ghost before and after the owned ones (a part's; none in a whole world).
            let own = w.ranks.own(w.particles.len());
            let starts = &self.csr.i_start;
            let b = &mut self.forces.bounds;
            b.clear();
            b.push(0);
            b.extend(
                (0..own.len().div_ceil(crate::LEAF) + 1)
                    .map(|c| starts[(own.start + c * crate::LEAF).min(own.end)] as usize),
            );
            b.push(pairs);
            self.built_for = Some(key);
            self.r_max = w.r_max();
            self.integrator.refresh(w);
        }
        let f = &mut self.forces;
        let moments = with_law!(&w.law, |law, _h| has_moments(law));
        // On one thread the force loop sums onto the particles in the order the integration
        // would (forces::Target): no per-pair outputs to write and gather. Laws with moments sum
        // theirs in an order of their own, so they keep the per-pair outputs.
        if rayon::current_num_threads() == 1 && !moments {
            f.out = Vec::new();
            let n = w.particles.len();
            if f.acc_dirty || f.acc.len() != n {
                f.acc.clear();
                f.acc.resize(n, Acc::default());
                f.acc_dirty = false;
            }
        } else {
            f.acc = Vec::new();
            f.out.resize(pairs, PairOut::default());
        }
        if moments {
            f.moments.resize(pairs, glam::DVec3::ZERO);
        } else {
            f.moments.clear();
        }
        // Unless this is the next step of the same run on the same list, any pair may carry a
        // history or an output.
        if self.next_step != Some((w.step, w.nb.rebuilds)) || rebuilt || f.touched.len() != pairs {
            f.touched.clear();
            f.touched.resize(pairs, true);
        }
        Ok(())
    }

    /// Contact forces from positions at t, velocities at t − dt/2 and the last L; records the
    /// stress, the contact counts and the contact dissipation.
    fn forces(&mut self, w: &mut World) -> Result<PairSums, StepError> {
        let (pairs, parts, mass, cell) = (&w.nb.pairs, &w.particles, &w.mass, &w.cell);
        let (dt, rot) = (w.dt, w.params.dynamics.rotation);
        let f = &mut self.forces;
        let (tch, chunks, bounds) = (&mut f.touched, &mut f.sums, &f.bounds);
        let moments = &mut f.moments;
        let target = if f.out.len() == pairs.len() {
            Target::Pairs(&mut f.out)
        } else {
            f.acc_dirty = true;
            Target::Particles(&mut f.acc)
        };
        with_law!(&mut w.law, |law, hist| pair_forces(
            chunks, bounds, law, hist, target, moments, tch, pairs, parts, mass, cell, dt, rot
        ));
        // The first and last entries hold the pairs whose first particle is a ghost.
        let own = &chunks[1..chunks.len() - 1];
        let add = |a: PairSums, b: PairSums| a.add(&b);
        let sums = w.ranks.fold(own, crate::LEAF, add).unwrap_or_default();
        if let Some((i, j)) = sums.bad {
            return Err(StepError::NonFinite { i, j, step: w.step });
        }
        let vol = w.cell.volume();
        w.measures.stress = sym(&sums.stress) * (1.0 / vol);
        w.measures.contacts = sums.contacts;
        w.measures.sliding = sums.sliding;
        w.energy.friction += sums.friction;
        w.energy.viscous += sums.viscous;
        w.energy.rolling += sums.rolling;
        Ok(sums)
    }

    /// The measures of the step, the cell's deformation, the strain and the energy account, the
    /// clock, and the skin criterion for the next rebuild.
    fn finish(&mut self, w: &mut World, sums: &PairSums, body: &BodySums, l: DMat3) {
        let vol = w.cell.volume();
        let np = w.ranks.total(w.particles.len()).max(1) as f64;
        let mean_contact = if sums.contacts > 0 {
            sums.fsum / sums.contacts as f64
        } else {
            0.0
        };
        w.measures.unbalanced = if mean_contact > 0.0 {
            body.unbalanced / np / mean_contact
        } else {
            1.0
        };
        w.energy.local_damping += body.damping;
        w.energy.kinetic = body.kinetic;

        let d_eps = sym(&l) * (-w.dt);
        w.energy.boundary_work += vol * ddot(&w.measures.stress, &d_eps);
        w.strain += d_eps;
        w.cell.advance(w.dt);
        w.dt_prev = w.dt;
        w.time += w.dt;
        w.step += 1;
        self.next_step = Some((w.step, w.nb.rebuilds));

        // Rebuild criterion: |r − r0| ≤ ‖H H0⁻¹ − I‖ |r0| + 2 max|disp| must stay below the skin.
        let f = w.cell.h * w.nb.h_ref.inverse() - DMat3::IDENTITY;
        let e = (ddot(&f, &f)).sqrt();
        let skin = w.params.dynamics.skin;
        if 2.0 * body.max_disp2.sqrt() + e * (2.0 * self.r_max + skin) > 0.9 * skin {
            w.nb.pending = true;
        }
    }
}

/// Whether law `L` puts moments on the spheres ([`Law::MOMENTS`]).
fn has_moments<L: crate::law::Law>(_: &L) -> bool {
    L::MOMENTS
}
