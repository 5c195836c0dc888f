//! Cyclic and dynamic-properties stages measure the engineering shear strain: the direction a
//! scenario gives them has unit largest shear strain (the Mohr circle's diameter), in 3D too.

use conbal_core::math::get;
use conbal_core::program::StageKind;

fn stages(dim: u32, body: &str) -> Vec<StageKind> {
    let text = format!(
        "version = 1\ndimension = {dim}\n[material]\npreset = \"glass-beads\"\n[contact]\n\
         law = \"hertz-mindlin\"\n[packing]\ncount = 100\nradii = [\"0.5 mm\"]\n\
         [[stage]]\ntype = \"isotropic\"\nstress = \"100 kPa\"\n{body}"
    );
    let sc = conbal_scenario::parse(&text, "t.toml", std::path::Path::new(".")).unwrap();
    sc.stages.into_iter().map(|s| s.kind).collect()
}

/// 3D simple shear: ε12 = ½ (γ12 = 1), not the γoct-unit ε12 = 0.612; 3D triaxial compression:
/// ε11 − ε33 = 1; 2D: the same as the γ invariant (ε11 − ε22 = 1).
#[test]
fn directions_have_unit_largest_shear_strain() {
    let cyc = "[[stage]]\ntype = \"cyclic\"\namplitude = 0.001\ncycles = 1\ndirection = ";
    for (dim, dir, check) in [
        (3, "\"shear\"", (0, 1, 0.5)),
        (2, "\"shear\"", (0, 1, 0.5)),
        (3, "\"compression\"", (0, 0, 2.0 / 3.0)),
        (2, "\"compression\"", (0, 0, 0.5)),
    ] {
        let k = stages(dim, &format!("{cyc}{dir}\n"));
        let Some(StageKind::Cyclic(c)) = k.last() else {
            panic!("not a cyclic stage")
        };
        let (a, b, want) = check;
        assert!(
            (get(&c.direction, a, b) - want).abs() < 1e-12,
            "{dim}D {dir}: {:?}",
            c.direction
        );
    }
    let k = stages(3, "[[stage]]\ntype = \"dynamic-properties\"\n");
    let Some(StageKind::DynamicProperties(spec)) = k.last() else {
        panic!("not a dynamic-properties stage")
    };
    assert!((get(&spec.direction, 0, 1) - 0.5).abs() < 1e-12);
    assert!(spec.simple, "simple shear by default");
    assert_eq!(spec.amplitudes.len(), 13);
    assert!(
        (spec.amplitudes[0] - 1e-6).abs() < 1e-18 && (spec.amplitudes[12] - 1e-2).abs() < 1e-14
    );
}
