//! Contact model: static stiffness, damping that never pulls, bounded and
//! opposing friction, and box faces.

use nalgebra::{Matrix3, Vector3};
use reflex_sim::{BoxFace, ContactWorld, PlanePlacement, SurfaceConfig, SurfaceShape};

fn plane(k: f64, c: f64, mu: f64) -> SurfaceConfig {
    SurfaceConfig {
        shape: SurfaceShape::Plane {
            normal: [0.0, 0.0, 1.0],
            placement: PlanePlacement::Point([0.0, 0.0, 0.1]),
        },
        stiffness_n_per_m: k,
        damping_ns_per_m: c,
        friction: mu,
        friction_velocity_m_s: 0.001,
    }
}

#[test]
fn static_press_gives_k_times_depth() {
    for k in [5e3, 2e4, 1e5] {
        let mut w = ContactWorld::new(&[plane(k, 50.0, 0.3)], &Vector3::zeros());
        for depth in [1e-4, 1e-3, 5e-3] {
            let x = Vector3::new(0.2, -0.1, 0.1 - depth);
            let s = w.evaluate(&x, &Vector3::zeros(), None);
            let f = s.force_on_tool.norm();
            assert!(
                (f - k * depth).abs() <= 0.01 * k * depth,
                "k {k} δ {depth}: |F| {f}"
            );
            // Pushes the tool out of the surface (+z).
            assert!(s.force_on_tool.z > 0.0 && s.in_contact());
            assert!((s.penetration - depth).abs() < 1e-12);
        }
        let free = w.evaluate(&Vector3::new(0.0, 0.0, 0.1 + 1e-6), &Vector3::zeros(), None);
        assert_eq!(free.force_on_tool, Vector3::zeros());
        assert!(!free.in_contact());
    }
}

#[test]
fn gap_places_the_plane_against_the_normal_from_the_start() {
    let mut cfg = plane(1e4, 0.0, 0.0);
    cfg.shape = SurfaceShape::Plane {
        normal: [0.0, 0.0, 1.0],
        placement: PlanePlacement::Gap(0.02),
    };
    let start = Vector3::new(0.5, 0.1, 0.3);
    let mut w = ContactWorld::new(&[cfg], &start);
    assert!(
        !w.evaluate(
            &(start - Vector3::new(0.0, 0.0, 0.0199)),
            &Vector3::zeros(),
            None
        )
        .in_contact()
    );
    let s = w.evaluate(
        &(start - Vector3::new(0.0, 0.0, 0.021)),
        &Vector3::zeros(),
        None,
    );
    assert!((s.force_on_tool.z - 10.0).abs() < 1e-9, "{s:?}");
}

#[test]
fn damping_never_pulls() {
    let k = 2e4;
    let c = 500.0;
    let mut w = ContactWorld::new(&[plane(k, c, 0.0)], &Vector3::zeros());
    // Separating fast at small depth: k δ − c v < 0 would pull; it must not.
    let x = Vector3::new(0.0, 0.0, 0.1 - 1e-4);
    for vz in [0.0, 0.001, 0.01, 0.1, 1.0, 10.0] {
        let s = w.evaluate(&x, &Vector3::new(0.0, 0.0, vz), None);
        assert!(
            s.force_on_tool.z >= 0.0,
            "separating at {vz} m/s: Fz {}",
            s.force_on_tool.z
        );
        assert!(s.normal_force >= 0.0);
        let expected = (k * 1e-4 - c * vz).max(0.0);
        assert!((s.force_on_tool.z - expected).abs() < 1e-9);
    }
    // Pressing in: damping adds.
    let s = w.evaluate(&x, &Vector3::new(0.0, 0.0, -0.01), None);
    assert!((s.force_on_tool.z - (k * 1e-4 + c * 0.01)).abs() < 1e-9);
    // Outside the surface, no damping force at all, whatever the velocity.
    let s = w.evaluate(
        &Vector3::new(0.0, 0.0, 0.2),
        &Vector3::new(0.0, 0.0, -5.0),
        None,
    );
    assert_eq!(s.force_on_tool, Vector3::zeros());
}

#[test]
fn friction_opposes_sliding_and_is_bounded_by_mu_fn() {
    let mu = 0.4;
    let mut w = ContactWorld::new(&[plane(2e4, 0.0, mu)], &Vector3::zeros());
    let x = Vector3::new(0.0, 0.0, 0.1 - 0.002); // f_n = 40 N
    let f_n = 40.0;
    for (vx, vy) in [
        (1e-5, 0.0),
        (1e-3, 0.0),
        (0.0, -0.01),
        (0.05, 0.05),
        (-1.0, 0.3),
    ] {
        let v = Vector3::new(vx, vy, 0.0);
        let s = w.evaluate(&x, &v, None);
        let ft = Vector3::new(s.force_on_tool.x, s.force_on_tool.y, 0.0);
        assert!(ft.dot(&v) < 0.0, "opposes sliding at {v:?}");
        assert!(
            ft.norm() <= mu * f_n * (1.0 + 1e-12),
            "bounded: {}",
            ft.norm()
        );
        assert!(
            (ft.normalize() + v.normalize()).norm() < 1e-9,
            "antiparallel"
        );
        assert!(
            (s.force_on_tool.z - f_n).abs() < 1e-9,
            "normal part unchanged"
        );
    }
    // Well above the regularisation speed it reaches μ F_n.
    let s = w.evaluate(&x, &Vector3::new(0.1, 0.0, 0.0), None);
    assert!((s.force_on_tool.x.abs() - mu * f_n).abs() < 1e-3 * mu * f_n);
    // The mobility cap only ever reduces friction.
    let m_inv = Matrix3::identity() * 10.0;
    let capped = w.evaluate(&x, &Vector3::new(1e-4, 0.0, 0.0), Some((&m_inv, 0.00025)));
    let free = w.evaluate(&x, &Vector3::new(1e-4, 0.0, 0.0), None);
    assert!(capped.force_on_tool.x.abs() <= free.force_on_tool.x.abs());
    assert!(capped.force_on_tool.x < 0.0);
}

fn cube() -> SurfaceConfig {
    SurfaceConfig {
        shape: SurfaceShape::Box {
            centre_m: [1.0, 0.0, 0.0],
            half_extents_m: [0.1, 0.2, 0.3],
            euler_zyx_rad: [0.0, 0.0, 30f64.to_radians()],
        },
        stiffness_n_per_m: 1e4,
        damping_ns_per_m: 0.0,
        friction: 0.0,
        friction_velocity_m_s: 0.001,
    }
}

#[test]
fn box_contact_picks_the_face_it_is_pressed_through() {
    let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians());
    let centre = Vector3::new(1.0, 0.0, 0.0);
    let cases = [
        // (box-local point, expected face, expected outward local normal)
        (
            Vector3::new(0.0, 0.0, 0.3 - 0.001),
            BoxFace {
                axis: 2,
                positive: true,
            },
            Vector3::z(),
        ),
        (
            Vector3::new(0.05, 0.1, -0.3 + 0.002),
            BoxFace {
                axis: 2,
                positive: false,
            },
            -Vector3::z(),
        ),
        (
            Vector3::new(0.1 - 0.003, 0.0, 0.1),
            BoxFace {
                axis: 0,
                positive: true,
            },
            Vector3::x(),
        ),
        (
            Vector3::new(0.0, -0.2 + 0.001, 0.0),
            BoxFace {
                axis: 1,
                positive: false,
            },
            -Vector3::y(),
        ),
    ];
    for (local, face, n_local) in cases {
        let mut w = ContactWorld::new(&[cube()], &Vector3::zeros());
        let x = centre + rot * local;
        let s = w.evaluate(&x, &Vector3::zeros(), None);
        assert_eq!(w.surfaces()[0].active_face(), Some(face), "at {local:?}");
        let depth = match face.axis {
            a if face.positive => [0.1, 0.2, 0.3][a] - local[a],
            a => [0.1, 0.2, 0.3][a] + local[a],
        };
        let expected = rot * n_local * 1e4 * depth;
        assert!(
            (s.force_on_tool - expected).norm() < 1e-9,
            "{:?} vs {expected:?}",
            s.force_on_tool
        );
    }
}

#[test]
fn a_deep_push_stays_on_the_entry_face() {
    let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians());
    let centre = Vector3::new(1.0, 0.0, 0.0);
    let mut w = ContactWorld::new(&[cube()], &Vector3::zeros());
    // Enter through +x, then push 0.15 m in: past the centre in x, where −x
    // would be the nearest face. The force must still push out through +x.
    for i in 0..=150 {
        let local = Vector3::new(0.1 - 0.001 * i as f64, 0.0, 0.0);
        let s = w.evaluate(&(centre + rot * local), &Vector3::zeros(), None);
        let out = rot * Vector3::x();
        assert!(s.force_on_tool.dot(&out) > 0.0 || i == 0, "step {i}");
    }
    assert_eq!(
        w.surfaces()[0].active_face(),
        Some(BoxFace {
            axis: 0,
            positive: true
        })
    );
    // Leaving the box forgets the face.
    let _ = w.evaluate(
        &(centre + Vector3::new(0.0, 0.0, 1.0)),
        &Vector3::zeros(),
        None,
    );
    assert_eq!(w.surfaces()[0].active_face(), None);
}
