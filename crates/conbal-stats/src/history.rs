//! The schema of `history.csv`, in one place: the run's writer formats its rows from it and the
//! plots read their columns by it, so the two cannot drift apart. Values are SI (strains as
//! numbers, stresses in Pa, energies in J); the definitions are those of `docs/physics.md`.

use conbal_core::math::{gamma_invariant, get, mean_normal, tau_invariant, Dim, VOIGT};
use conbal_core::program::Run;

/// One column of `history.csv`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Column {
    /// Stage number as in the scenario file (from 1; the preparation of a generated packing is
    /// stage 0).
    Stage,
    /// Steps done.
    Step,
    /// Simulated time (s).
    Time,
    /// Accumulated strain ε11 (compression positive).
    E11,
    /// ε22.
    E22,
    /// ε33.
    E33,
    /// ε12 (tensor component; γ12 = 2ε12).
    E12,
    /// ε13.
    E13,
    /// ε23.
    E23,
    /// Love–Weber stress σ11 (Pa, compression positive).
    S11,
    /// σ22 (Pa).
    S22,
    /// σ33 (Pa).
    S33,
    /// σ12 (Pa).
    S12,
    /// σ13 (Pa).
    S13,
    /// σ23 (Pa).
    S23,
    /// Mean stress p (Pa).
    P,
    /// τoct in 3D, the in-plane τ in 2D (Pa).
    TauOct,
    /// γoct in 3D, the in-plane γ in 2D.
    GammaOct,
    /// Volumetric strain εv (contraction positive).
    Ev,
    /// Porosity (area porosity in 2D).
    Porosity,
    /// Contacts.
    Contacts,
    /// Coordination number 2Nc/Np.
    Cn,
    /// Mechanical coordination number (rattlers left out).
    CnMech,
    /// Share of contacts at the Coulomb limit.
    SlidingFraction,
    /// Unbalanced-force ratio.
    Unbalanced,
    /// Time step (s).
    Dt,
    /// Work done by the cell, ∫ V σ:dε (J).
    WBoundary,
    /// Elastic energy stored in the contacts (J).
    EElastic,
    /// Kinetic energy of the fluctuations (J).
    EKinetic,
    /// Dissipated by contact friction (J).
    DFriction,
    /// Dissipated by local damping (J).
    DDamping,
    /// Dissipated by viscous contact damping (J).
    DViscous,
    /// Strain ε11 since the start of the row's stage.
    StageE11,
    /// ε22 since the stage start.
    StageE22,
    /// ε33 since the stage start.
    StageE33,
    /// ε12 since the stage start.
    StageE12,
    /// ε13 since the stage start.
    StageE13,
    /// ε23 since the stage start.
    StageE23,
    /// Volumetric strain since the stage start.
    StageEv,
    /// Deviator stress q: σ11 − (σ22 + σ33)/2 in 3D, σ11 − σ22 in 2D (Pa).
    Q,
    /// Pore pressure ratio ru = 1 − p / p0, p0 the mean stress at the stage start (the excess
    /// pore pressure of an undrained stage over p0; about 0 on a drained one).
    Ru,
    /// Principal stress ratio σ3/σ1 (in the plane in 2D): K0 after one-dimensional compression.
    K0,
    /// The strain along the row's stage's own direction since its start (shear and cyclic
    /// stages: along their direction, the engineering γ of cyclic ones; triaxial: ε11; strain
    /// paths: the leading component), else the shear invariant of the stage's strain.
    StageGamma,
    /// Cycles done in the row's stage (cyclic stages; 0 for the others).
    Cycles,
    /// Dissipated by rolling and twisting slip (J); 0 without rolling resistance.
    DRolling,
    /// Void ratio e = n / (1 − n) (area void ratio in 2D).
    VoidRatio,
    /// Relative density (e_max − e) / (e_max − e_min), a fraction; NaN when the packing's
    /// void-ratio limits are not known.
    RelativeDensity,
}

impl Column {
    /// Every column, in file order.
    pub const ALL: [Column; 47] = [
        Column::Stage,
        Column::Step,
        Column::Time,
        Column::E11,
        Column::E22,
        Column::E33,
        Column::E12,
        Column::E13,
        Column::E23,
        Column::S11,
        Column::S22,
        Column::S33,
        Column::S12,
        Column::S13,
        Column::S23,
        Column::P,
        Column::TauOct,
        Column::GammaOct,
        Column::Ev,
        Column::Porosity,
        Column::Contacts,
        Column::Cn,
        Column::CnMech,
        Column::SlidingFraction,
        Column::Unbalanced,
        Column::Dt,
        Column::WBoundary,
        Column::EElastic,
        Column::EKinetic,
        Column::DFriction,
        Column::DDamping,
        Column::DViscous,
        Column::StageE11,
        Column::StageE22,
        Column::StageE33,
        Column::StageE12,
        Column::StageE13,
        Column::StageE23,
        Column::StageEv,
        Column::Q,
        Column::Ru,
        Column::K0,
        Column::StageGamma,
        Column::Cycles,
        Column::DRolling,
        Column::VoidRatio,
        Column::RelativeDensity,
    ];

    /// The column's name in the header.
    pub fn name(self) -> &'static str {
        match self {
            Column::Stage => "stage",
            Column::Step => "step",
            Column::Time => "time",
            Column::E11 => "e11",
            Column::E22 => "e22",
            Column::E33 => "e33",
            Column::E12 => "e12",
            Column::E13 => "e13",
            Column::E23 => "e23",
            Column::S11 => "s11",
            Column::S22 => "s22",
            Column::S33 => "s33",
            Column::S12 => "s12",
            Column::S13 => "s13",
            Column::S23 => "s23",
            Column::P => "p",
            Column::TauOct => "tau_oct",
            Column::GammaOct => "gamma_oct",
            Column::Ev => "ev",
            Column::Porosity => "porosity",
            Column::Contacts => "contacts",
            Column::Cn => "cn",
            Column::CnMech => "cn_mech",
            Column::SlidingFraction => "sliding_fraction",
            Column::Unbalanced => "unbalanced",
            Column::Dt => "dt",
            Column::WBoundary => "w_boundary",
            Column::EElastic => "e_elastic",
            Column::EKinetic => "e_kinetic",
            Column::DFriction => "d_friction",
            Column::DDamping => "d_damping",
            Column::DViscous => "d_viscous",
            Column::StageE11 => "stage_e11",
            Column::StageE22 => "stage_e22",
            Column::StageE33 => "stage_e33",
            Column::StageE12 => "stage_e12",
            Column::StageE13 => "stage_e13",
            Column::StageE23 => "stage_e23",
            Column::StageEv => "stage_ev",
            Column::Q => "q",
            Column::Ru => "ru",
            Column::K0 => "k0",
            Column::StageGamma => "stage_gamma",
            Column::Cycles => "cycles",
            Column::DRolling => "d_rolling",
            Column::VoidRatio => "void_ratio",
            Column::RelativeDensity => "relative_density",
        }
    }
}

/// The strain columns in Voigt order (11, 22, 33, 12, 13, 23).
pub const STRAIN: [Column; 6] = [
    Column::E11,
    Column::E22,
    Column::E33,
    Column::E12,
    Column::E13,
    Column::E23,
];

/// The stress columns in Voigt order.
pub const STRESS: [Column; 6] = [
    Column::S11,
    Column::S22,
    Column::S33,
    Column::S12,
    Column::S13,
    Column::S23,
];

/// The header line of `history.csv`, without its newline.
pub fn header() -> String {
    let names: Vec<&str> = Column::ALL.iter().map(|c| c.name()).collect();
    names.join(",")
}

/// A cell of a row: counts print as integers, the rest as the shortest decimal that reads back
/// to the same f64.
enum Cell {
    Count(u64),
    Real(f64),
}

/// One row of `history.csv` for the current state of `run`, with its newline, labelled with the
/// current stage.
pub fn row(run: &Run) -> String {
    row_of_stage(
        run,
        run.progress.stage.min(run.stages.len().saturating_sub(1)),
    )
}

/// One row of `history.csv` for the current state of `run` labelled with the stage of index
/// `index` (from 0): the final state of a stage that has just ended carries that stage's number.
pub fn row_of_stage(run: &Run, index: usize) -> String {
    let w = &run.world;
    let dim = w.dim();
    let e = &w.strain;
    let s = &w.measures.stress;
    let totals = w.contact_totals();
    let (cn, cn_mech) = (totals.cn(), totals.cn_mech());
    let contacts = w.measures.contacts;
    let en = &w.energy;
    let (e0, p0) = run.stage_start(index + 1);
    let de = *e - e0;
    let p = mean_normal(s, dim);
    let trace = |m: &conbal_core::glam::DMat3| match dim {
        Dim::Three => m.x_axis.x + m.y_axis.y + m.z_axis.z,
        Dim::Two => m.x_axis.x + m.y_axis.y,
    };
    let cell = |c: Column| -> Cell {
        let voigt = |k: usize, m: &conbal_core::glam::DMat3| {
            let (a, b) = VOIGT[k];
            Cell::Real(get(m, a, b))
        };
        match c {
            Column::Stage => Cell::Count(run.number(index) as u64),
            Column::Step => Cell::Count(w.step),
            Column::Time => Cell::Real(w.time),
            Column::E11 => voigt(0, e),
            Column::E22 => voigt(1, e),
            Column::E33 => voigt(2, e),
            Column::E12 => voigt(3, e),
            Column::E13 => voigt(4, e),
            Column::E23 => voigt(5, e),
            Column::S11 => voigt(0, s),
            Column::S22 => voigt(1, s),
            Column::S33 => voigt(2, s),
            Column::S12 => voigt(3, s),
            Column::S13 => voigt(4, s),
            Column::S23 => voigt(5, s),
            Column::P => Cell::Real(p),
            Column::TauOct => Cell::Real(tau_invariant(s, dim)),
            Column::GammaOct => Cell::Real(gamma_invariant(e, dim)),
            Column::Ev => Cell::Real(trace(e)),
            Column::Porosity => Cell::Real(w.porosity()),
            Column::Contacts => Cell::Count(contacts as u64),
            Column::Cn => Cell::Real(cn),
            Column::CnMech => Cell::Real(cn_mech),
            Column::SlidingFraction => Cell::Real(if contacts > 0 {
                w.measures.sliding as f64 / contacts as f64
            } else {
                0.0
            }),
            Column::Unbalanced => Cell::Real(w.measures.unbalanced),
            Column::Dt => Cell::Real(w.dt),
            Column::WBoundary => Cell::Real(en.boundary_work),
            Column::EElastic => Cell::Real(totals.elastic_energy),
            Column::EKinetic => Cell::Real(en.kinetic),
            Column::DFriction => Cell::Real(en.friction),
            Column::DDamping => Cell::Real(en.local_damping),
            Column::DViscous => Cell::Real(en.viscous),
            Column::StageE11 => voigt(0, &de),
            Column::StageE22 => voigt(1, &de),
            Column::StageE33 => voigt(2, &de),
            Column::StageE12 => voigt(3, &de),
            Column::StageE13 => voigt(4, &de),
            Column::StageE23 => voigt(5, &de),
            Column::StageEv => Cell::Real(trace(&de)),
            Column::Q => Cell::Real(match dim {
                Dim::Three => get(s, 0, 0) - 0.5 * (get(s, 1, 1) + get(s, 2, 2)),
                Dim::Two => get(s, 0, 0) - get(s, 1, 1),
            }),
            Column::Ru => Cell::Real(if p0 > 0.0 { 1.0 - p / p0 } else { 0.0 }),
            Column::K0 => Cell::Real(conbal_core::math::principal_ratio(s, dim)),
            Column::StageGamma => Cell::Real(run.stage_along(index)),
            Column::Cycles => Cell::Real(run.stage_cycles(index)),
            Column::DRolling => Cell::Real(en.rolling),
            Column::VoidRatio => Cell::Real(w.void_ratio()),
            Column::RelativeDensity => Cell::Real(w.relative_density().unwrap_or(f64::NAN)),
        }
    };
    let mut out = String::with_capacity(512);
    for (k, c) in Column::ALL.iter().enumerate() {
        if k > 0 {
            out.push(',');
        }
        match cell(*c) {
            Cell::Count(n) => out.push_str(&n.to_string()),
            Cell::Real(x) => out.push_str(&x.to_string()),
        }
    }
    out.push('\n');
    out
}

/// The schema of `contact.csv` (the single-contact laboratory): one row per increment.
pub mod contact {
    /// Segment number, from 1.
    pub const SEGMENT: &str = "segment";
    /// Increment within the segment, from 1.
    pub const INCREMENT: &str = "increment";
    /// Overlap δ (m).
    pub const OVERLAP: &str = "overlap";
    /// Tangential displacement of sphere 2 relative to sphere 1 along t1 (m).
    pub const DISP_T1: &str = "disp_t1";
    /// ... along t2 (m).
    pub const DISP_T2: &str = "disp_t2";
    /// Normal force (N).
    pub const FN: &str = "fn";
    /// Tangential load along t1, with the sign of the displacement that produced it (N).
    pub const FT1: &str = "ft1";
    /// ... along t2 (N).
    pub const FT2: &str = "ft2";
    /// Cumulative dissipation by friction and by rolling and twisting slip (J).
    pub const DISSIPATED: &str = "dissipated";
    /// Relative rolling rotation of sphere 2 from sphere 1 about t1 (rad).
    pub const ROLL1: &str = "roll1";
    /// ... about t2 (rad).
    pub const ROLL2: &str = "roll2";
    /// Rolling moment about t1, with the sign of the rotation that produced it (N m).
    pub const MR1: &str = "mr1";
    /// ... about t2 (N m).
    pub const MR2: &str = "mr2";
    /// Relative twist of sphere 2 from sphere 1 about the normal (rad).
    pub const TWIST: &str = "twist";
    /// Twisting moment, with the sign of the twist that produced it (N m).
    pub const MT: &str = "mt";
    /// Every column, in file order.
    pub const ALL: [&str; 15] = [
        SEGMENT, INCREMENT, OVERLAP, DISP_T1, DISP_T2, FN, FT1, FT2, DISSIPATED, ROLL1, ROLL2, MR1,
        MR2, TWIST, MT,
    ];
}

/// The schema of `loci.csv` (one row per yield point) and `loci-summary.csv` (one per locus).
pub mod loci {
    /// Locus number through the run, from 1.
    pub const LOCUS: &str = "locus";
    /// Prestrain level (0 for none).
    pub const LEVEL: &str = "level";
    /// Unit prestrain direction in plot coordinates, first axis.
    pub const DIRECTION_1: &str = "direction_1";
    /// ... second axis.
    pub const DIRECTION_2: &str = "direction_2";
    /// Stress at the yield point in plot coordinates, first axis (Pa).
    pub const STRESS_1: &str = "stress_1";
    /// ... second axis (Pa).
    pub const STRESS_2: &str = "stress_2";
    /// The columns of `loci.csv`, in file order.
    pub const POINTS: [&str; 11] = [
        LOCUS,
        LEVEL,
        DIRECTION_1,
        DIRECTION_2,
        "probe",
        "angle_deg",
        "strain_1",
        "strain_2",
        STRESS_1,
        STRESS_2,
        "p",
    ];
    /// The columns of `loci-summary.csv`, in file order.
    pub const SUMMARY: [&str; 12] = [
        LOCUS,
        LEVEL,
        DIRECTION_1,
        DIRECTION_2,
        "origin_1",
        "origin_2",
        "point1_1",
        "point1_2",
        "point2_1",
        "point2_2",
        "width_along",
        "width_across",
    ];
}
