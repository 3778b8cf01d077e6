//! Forward kinematics and the geometric Jacobian of both shipped arms against
//! closed-form values and central finite differences of FK.

use nalgebra::{IsometryMatrix3, Matrix3, SVector, UnitQuaternion, Vector3, Vector6};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use reflex_kinematics::pose::rotation_vector_of_matrix;
use reflex_kinematics::{
    ArmSpec, Chain, Jacobian, jacobian_of_point, rotate_jacobian, shift_jacobian, shift_wrench,
};

const MERLIN: &str = include_str!("../../../config/arms/merlin.toml");
const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");
const CONFIGS: usize = 200;
/// Step of the central differences (rad): truncation error ~h² and rounding
/// ~ε/h are both far below the 1e-7 tolerance.
const H: f64 = 1e-5;
const TOL: f64 = 1e-7;

fn merlin() -> (ArmSpec, Chain<6>) {
    let spec = ArmSpec::from_toml_str(MERLIN, "config/arms/merlin.toml").unwrap();
    let chain = *spec.chain.as_six().unwrap();
    (spec, chain)
}

fn freflex() -> (ArmSpec, Chain<7>) {
    let spec = ArmSpec::from_toml_str(FREFLEX, "config/arms/freflex.toml").unwrap();
    let chain = *spec.chain.as_seven().unwrap();
    (spec, chain)
}

fn random_q<const N: usize>(rng: &mut StdRng, chain: &Chain<N>) -> SVector<f64, N> {
    SVector::<f64, N>::from_fn(|i, _| {
        let l = chain.limits[i];
        rng.random_range(l.min..=l.max)
    })
}

fn matrix_iso(iso: &nalgebra::Isometry3<f64>) -> IsometryMatrix3<f64> {
    IsometryMatrix3::from_parts(iso.translation, iso.rotation.to_rotation_matrix())
}

/// Central-difference Jacobian of a pose function: linear rows from the
/// position, angular rows from rotvec(R(q+h eᵢ)·R(q−h eᵢ)ᵀ) / 2h. Both are in
/// the frame the pose function reports in.
fn fd_jacobian<const N: usize>(
    pose: impl Fn(&SVector<f64, N>) -> (Matrix3<f64>, Vector3<f64>),
    q: &SVector<f64, N>,
) -> Jacobian<N> {
    let mut j = Jacobian::<N>::zeros();
    for i in 0..N {
        let mut qp = *q;
        let mut qm = *q;
        qp[i] += H;
        qm[i] -= H;
        let (rp, pp) = pose(&qp);
        let (rm, pm) = pose(&qm);
        let v = (pp - pm) / (2.0 * H);
        let w = rotation_vector_of_matrix(&(rp * rm.transpose())) / (2.0 * H);
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&w);
    }
    j
}

/// Largest difference, linear rows scaled to the file's length unit.
fn worst_difference<const N: usize>(a: &Jacobian<N>, b: &Jacobian<N>, length_scale: f64) -> f64 {
    let d = a - b;
    let lin = d.fixed_rows::<3>(0).amax() * length_scale;
    let ang = d.fixed_rows::<3>(3).amax();
    lin.max(ang)
}

fn wrist_pose<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
) -> (Matrix3<f64>, Vector3<f64>) {
    let t = chain.fk(q);
    (
        t.rotation.to_rotation_matrix().into_inner(),
        t.translation.vector,
    )
}

#[test]
fn merlin_wrist_at_zero_is_at_the_paper_position() {
    let (spec, chain) = merlin();
    let q = SVector::<f64, 6>::zeros();
    let p = chain.fk(&q).translation.vector * spec.length_scale;
    assert!((p - Vector3::new(34.625, 11.9, 0.0)).amax() < 1e-12, "{p}");
    let fused = chain.prepared().fk_and_jacobian(&q);
    assert!((fused.position * spec.length_scale - p).amax() < 1e-12);
}

fn check_wrist_jacobian<const N: usize>(spec: &ArmSpec, chain: &Chain<N>, seed: u64) {
    let mut rng = StdRng::seed_from_u64(seed);
    let prepared = chain.prepared();
    let mut worst: f64 = 0.0;
    for _ in 0..CONFIGS {
        let q = random_q(&mut rng, chain);
        let fused = prepared.fk_and_jacobian(&q);
        let fd = fd_jacobian(|q| wrist_pose(chain, q), &q);
        worst = worst.max(worst_difference(&fused.jacobian, &fd, spec.length_scale));

        // The fused pose is FK's, and every way of building J agrees.
        let t = chain.fk(&q);
        assert!((fused.position - t.translation.vector).amax() < 1e-14);
        let r = t.rotation.to_rotation_matrix().into_inner();
        assert!((fused.rotation - r).amax() < 1e-12);
        assert!((fused.pose().rotation.angle_to(&t.rotation)) < 1e-12);
        let frames = chain.frames(&q);
        assert!((frames[N - 1].translation.vector - t.translation.vector).amax() < 1e-14);
        let from_frames = jacobian_of_point(&frames, &t.translation.vector);
        assert!((from_frames - fused.jacobian).amax() < 1e-12);
        assert!((chain.fk_and_jacobian(&q).jacobian - fused.jacobian).amax() < 1e-14);
    }
    assert!(worst < TOL, "{}: worst |J − FD| = {worst:e}", spec.name);
}

#[test]
fn merlin_jacobian_matches_finite_differences() {
    let (spec, chain) = merlin();
    check_wrist_jacobian(&spec, &chain, 1);
}

#[test]
fn freflex_jacobian_matches_finite_differences() {
    let (spec, chain) = freflex();
    check_wrist_jacobian(&spec, &chain, 2);
}

/// The Jacobian of a tool frame (MRF, Grip) and the same Jacobian expressed
/// in the tool's own frame and in the World.
fn check_tool_jacobian<const N: usize>(
    spec: &ArmSpec,
    chain: &Chain<N>,
    tool: &nalgebra::Isometry3<f64>,
    seed: u64,
) {
    let mut rng = StdRng::seed_from_u64(seed);
    let prepared = chain.prepared();
    let tool_m = matrix_iso(tool);
    let world_from_0 = spec.frames.frame0_in_world();
    let world_r = world_from_0.rotation.to_rotation_matrix().into_inner();
    let tool_pose = |q: &SVector<f64, N>| {
        let t = chain.fk(q) * tool;
        (
            t.rotation.to_rotation_matrix().into_inner(),
            t.translation.vector,
        )
    };
    let mut worst: f64 = 0.0;
    for _ in 0..CONFIGS {
        let q = random_q(&mut rng, chain);
        let fused = prepared.fk_and_jacobian_of(&q, &tool_m);
        let (r, p) = tool_pose(&q);
        assert!((fused.position - p).amax() < 1e-14);
        assert!((fused.rotation - r).amax() < 1e-12);

        // In frame 0.
        let fd0 = fd_jacobian(tool_pose, &q);
        worst = worst.max(worst_difference(&fused.jacobian, &fd0, spec.length_scale));

        // In the tool frame: FD of the tool pose, rotated into the tool axes
        // at q (velocities of the tool origin relative to frame 0).
        let fd_tool = rotate_jacobian(&r.transpose(), &fd0);
        let in_tool = fused.jacobian_in_own_frame();
        worst = worst.max(worst_difference(&in_tool, &fd_tool, spec.length_scale));

        // In the World: FD of the World pose directly.
        let world_pose = |q: &SVector<f64, N>| {
            let t = world_from_0 * chain.fk(q) * tool;
            (
                t.rotation.to_rotation_matrix().into_inner(),
                t.translation.vector,
            )
        };
        let fd_world = fd_jacobian(world_pose, &q);
        let in_world = rotate_jacobian(&world_r, &fused.jacobian);
        worst = worst.max(worst_difference(&in_world, &fd_world, spec.length_scale));

        // Moving the point of interest from the Wrist to the tool origin.
        let wrist = prepared.fk_and_jacobian(&q);
        let offset = fused.position - wrist.position;
        let shifted = shift_jacobian(&wrist.jacobian, &offset);
        assert!((shifted - fused.jacobian).amax() < 1e-12);

        // Same joint torques from a wrench about the tool or about the Wrist.
        let wrench_tool = Vector6::new(3.0, -2.0, 5.0, 0.4, -0.1, 0.2);
        let wrench_wrist = shift_wrench(&wrench_tool, &(-offset));
        let tau_tool = fused.jacobian.transpose() * wrench_tool;
        let tau_wrist = wrist.jacobian.transpose() * wrench_wrist;
        assert!((tau_tool - tau_wrist).amax() < 1e-12);
    }
    assert!(worst < TOL, "{}: worst |J − FD| = {worst:e}", spec.name);
}

#[test]
fn merlin_mrf_jacobian_in_several_frames() {
    let (spec, chain) = merlin();
    // A tool frame with a rotation too, so that the orientation part is tested.
    let mrf = spec.frames.mrf_in_wrist.unwrap()
        * nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(0.01, -0.02, 0.03),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 0.9),
        );
    check_tool_jacobian(&spec, &chain, &mrf, 3);
}

#[test]
fn freflex_grip_jacobian_in_several_frames() {
    let (spec, chain) = freflex();
    let grip = spec.frames.grip_in_wrist.unwrap()
        * nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(-0.02, 0.01, 0.0),
            UnitQuaternion::from_euler_angles(-0.5, 0.4, 0.1),
        );
    let mut shifted = spec.clone();
    // A World placement with a rotation, so the World case is not trivial.
    shifted.frames.base_in_world = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(-3.0, 0.5, 1.0),
        UnitQuaternion::from_euler_angles(0.1, 0.2, 1.3),
    );
    check_tool_jacobian(&shifted, &chain, &grip, 4);
}

#[test]
fn intermediate_frame_jacobian_matches_finite_differences() {
    let (spec, chain) = freflex();
    let mut rng = StdRng::seed_from_u64(5);
    for frame in 1..=7 {
        for _ in 0..20 {
            let q = random_q(&mut rng, &chain);
            let j = chain.jacobian_of_frame_origin(&q, frame).unwrap();
            let fd = fd_jacobian(
                |q| {
                    let f = chain.frames(q)[frame - 1];
                    (
                        f.rotation.to_rotation_matrix().into_inner(),
                        f.translation.vector,
                    )
                },
                &q,
            );
            let worst = worst_difference(&j, &fd, spec.length_scale);
            assert!(worst < TOL, "frame {frame}: {worst:e}");
            for c in frame..7 {
                assert_eq!(j.column(c).amax(), 0.0);
            }
        }
    }
    let q = SVector::<f64, 7>::zeros();
    assert!(chain.jacobian_of_frame_origin(&q, 0).is_none());
    assert!(chain.jacobian_of_frame_origin(&q, 8).is_none());
}

#[test]
fn merlin_wrist_singularity_drops_rank() {
    // θ5 = 0 aligns the axes of joints 4 and 6: J loses rank.
    let (_, chain) = merlin();
    let q = SVector::<f64, 6>::new(0.3, -0.5, 0.4, 0.7, 0.0, -0.2);
    let j = chain.fk_and_jacobian(&q).jacobian;
    assert!(reflex_kinematics::manipulability(&j) < 1e-12);
    assert!(reflex_kinematics::condition_number(&j) > 1e12);
    let q_ok = SVector::<f64, 6>::new(0.3, -0.5, 0.4, 0.7, 0.6, -0.2);
    let j_ok = chain.fk_and_jacobian(&q_ok).jacobian;
    assert!(reflex_kinematics::condition_number(&j_ok) < 1e3);
    // q = 0 is the outstretched arm (elbow) with θ5 = 0 too.
    let j0 = chain.fk_and_jacobian(&SVector::<f64, 6>::zeros()).jacobian;
    assert!(reflex_kinematics::manipulability(&j0) < 1e-12);
}
