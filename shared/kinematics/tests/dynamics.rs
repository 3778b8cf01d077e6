//! The FreFlex's `[[links]]` and `[dynamics]`: they load in SI, the gravity
//! torques are the gradient of the potential on the real 7-joint chain, and
//! malformed tables name their key.

use nalgebra::SVector;
use reflex_kinematics::GravityModel;
use reflex_kinematics::arm::ArmSpec;

const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");
const DEG: f64 = std::f64::consts::PI / 180.0;

fn freflex() -> ArmSpec {
    ArmSpec::from_toml_str(FREFLEX, "config/arms/freflex.toml").expect("shipped file loads")
}

/// A pose inside every joint limit of the shipped file.
fn q_start() -> SVector<f64, 7> {
    SVector::from([-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0]) * DEG
}

#[test]
fn shipped_links_load_in_si() {
    let spec = freflex();
    let d = spec.dynamics.as_ref().expect("freflex has [[links]]");
    assert_eq!(d.links.len(), 7);
    let total: f64 = d.links.iter().map(|l| l.mass_kg).sum();
    assert!((total - 3.8).abs() < 1e-9, "total mass {total}");
    // Upper-arm centre: 7.32 in back along z3.
    assert!((d.links[2].com.z + 7.32 * 0.0254).abs() < 1e-12);
    assert_eq!(d.motor_torque_limit_nm.len(), 7);
}

#[test]
fn gravity_is_the_gradient_of_the_potential_on_the_freflex() {
    let model = GravityModel::from_arm7(&freflex(), 1.0).expect("7-dof with links");
    for q in [
        q_start(),
        q_start() * 0.5,
        SVector::from([0.1, 1.0, -0.3, -1.2, 0.4, 1.5, 0.2]),
    ] {
        let tau = model.compensation(&q);
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q, q);
            qp[j] += h;
            qm[j] -= h;
            let d = (model.potential(&qp) - model.potential(&qm)) / (2.0 * h);
            assert!(
                (d - tau[j]).abs() < 1e-6,
                "joint {j}: ∂V/∂q {d} vs τ {}",
                tau[j]
            );
        }
        // Holding an arm of a few kg with ~0.7 m of reach takes a few N·m at
        // the shoulder, not zero and not hundreds.
        assert!(tau.amax() > 0.5 && tau.amax() < 30.0, "τ_g {tau:?}");
    }
}

#[test]
fn mass_matrix_is_symmetric_and_positive_definite_with_the_armature() {
    let model = GravityModel::from_arm7(&freflex(), 1.0).unwrap();
    let q = q_start();
    let m = model.mass_matrix(&q);
    assert!((m - m.transpose()).amax() < 1e-12);
    // Point-mass links can leave a joint with no inertia of its own (a mass on
    // its axis); with the armature added the matrix is positive definite.
    let arm = freflex().dynamics.unwrap().armature_kg_m2;
    let mut full = m;
    for (i, a) in arm.iter().enumerate() {
        full[(i, i)] += a;
    }
    assert!(
        full.cholesky().is_some(),
        "M + armature not positive definite: {full}"
    );
}

#[test]
fn links_without_dynamics_and_wrong_counts_name_their_key() {
    let no_dyn = FREFLEX.split("\n[dynamics]").next().unwrap();
    let e = ArmSpec::from_toml_str(no_dyn, "arm.toml")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("arm.toml: links:"), "{e}");
    let bad_mass = FREFLEX.replacen("mass_kg = 0.5", "mass_kg = -0.5", 1);
    let e = ArmSpec::from_toml_str(&bad_mass, "arm.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("arm.toml: links[0].mass_kg: expected a mass >= 0 kg"),
        "{e}"
    );
    let short = FREFLEX.replacen(
        "coulomb_nm = [0.05, 0.05, 0.03, 0.03, 0.02, 0.01, 0.01]",
        "coulomb_nm = [0.05, 0.05]",
        1,
    );
    let e = ArmSpec::from_toml_str(&short, "arm.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("arm.toml: dynamics.coulomb_nm: expected 7 numbers, got 2"),
        "{e}"
    );
    let zero_limit = FREFLEX.replacen("[15.0, 15.0,", "[0.0, 15.0,", 1);
    let e = ArmSpec::from_toml_str(&zero_limit, "arm.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("arm.toml: dynamics.motor_torque_limit_nm[0]: expected a number > 0"),
        "{e}"
    );
}
