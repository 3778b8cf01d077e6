//! Contact between the tool tip (the MRF origin) and the scenario's surfaces.
//!
//! Each surface is a penalty contact: when the tool point penetrates it by δ
//! along the surface normal n (unit, pointing out of the surface), the
//! environment pushes on the tool with
//!
//! - a normal force f_n·n, f_n = max(0, k·δ + c·δ̇), δ̇ = −v·n: the damping
//!   acts only while penetrating and the clamp means the surface never pulls
//!   the tool back in when it separates fast;
//! - a regularised Coulomb friction −μ·f_n·v_t / √(|v_t|² + v_ε²) against the
//!   sliding velocity v_t, so |F_t| < μ·f_n always, and → μ·f_n once sliding
//!   well above v_ε. There is no stiction: under a steady tangential load
//!   below μ·f_n the tool creeps at a speed below v_ε.
//!
//! **Signs.** [`ContactSample::force_on_tool`] is the force the environment
//! exerts on the tool, applied at the MRF origin, in CRF axes. Its moment
//! about the MRF origin is zero (a point contact at that point). The wrench
//! the slave exerts on the environment is its negative.

use nalgebra::{Matrix3, Rotation3, Vector3};
use reflex_kinematics::rotation_from_euler_zyx;

use reflex_scenario::world::{PlanePlacement, SurfaceConfig, SurfaceShape};

/// A face of a box: axis 0..3 of the box frame and side (+1 or −1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoxFace {
    /// Axis of the box frame normal to the face: 0 = x, 1 = y, 2 = z.
    pub axis: usize,
    /// True for the face on the +axis side of the box, false for the −axis side.
    pub positive: bool,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Shape {
    Plane {
        normal: Vector3<f64>,
        point: Vector3<f64>,
    },
    Box {
        centre: Vector3<f64>,
        /// Box axes in CRF (columns).
        rotation: Rotation3<f64>,
        half: Vector3<f64>,
        /// The face the tool entered through; kept until it leaves the box,
        /// so that a deep push is always resisted by the face it came in by.
        entry: Option<BoxFace>,
    },
}

/// One surface, placed in CRF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    shape: Shape,
    stiffness: f64,
    damping: f64,
    friction: f64,
    friction_velocity: f64,
}

/// What the surfaces do to the tool at one instant.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ContactSample {
    /// Force of the environment on the tool at the MRF origin, CRF axes, N.
    pub force_on_tool: Vector3<f64>,
    /// Sum of the normal force magnitudes f_n, N.
    pub normal_force: f64,
    /// Sum of the friction force magnitudes, N.
    pub friction_force: f64,
    /// Deepest penetration among the surfaces touched, m (0 when free).
    pub penetration: f64,
    /// Surfaces penetrated.
    pub contacts: u32,
    /// Index of the surface penetrated deepest, if any.
    pub deepest: Option<usize>,
}

impl ContactSample {
    /// The tool touches at least one surface.
    pub fn in_contact(&self) -> bool {
        self.contacts > 0
    }
}

impl Surface {
    /// Places a configured surface; `mrf_start` (CRF) anchors `gap_m` planes.
    pub fn new(cfg: &SurfaceConfig, mrf_start: &Vector3<f64>) -> Self {
        let shape = match cfg.shape {
            SurfaceShape::Plane { normal, placement } => {
                let n = Vector3::from(normal).normalize();
                let point = match placement {
                    PlanePlacement::Gap(gap) => mrf_start - gap * n,
                    PlanePlacement::Point(p) => Vector3::from(p),
                };
                Shape::Plane { normal: n, point }
            }
            SurfaceShape::Box {
                centre_m,
                half_extents_m,
                euler_zyx_rad,
            } => Shape::Box {
                centre: Vector3::from(centre_m),
                rotation: rotation_from_euler_zyx(&Vector3::from(euler_zyx_rad)),
                half: Vector3::from(half_extents_m),
                entry: None,
            },
        };
        Self {
            shape,
            stiffness: cfg.stiffness_n_per_m,
            damping: cfg.damping_ns_per_m,
            friction: cfg.friction,
            friction_velocity: cfg.friction_velocity_m_s,
        }
    }

    /// The face of a box the tool is pushing on (None for planes or when outside).
    pub fn active_face(&self) -> Option<BoxFace> {
        match self.shape {
            Shape::Box { entry, .. } => entry,
            Shape::Plane { .. } => None,
        }
    }

    /// Outward normal and penetration depth when `x` is inside; updates a
    /// box's entry face.
    fn penetration(&mut self, x: &Vector3<f64>) -> Option<(Vector3<f64>, f64)> {
        match &mut self.shape {
            Shape::Plane { normal, point } => {
                let depth = (*point - x).dot(normal);
                (depth > 0.0).then_some((*normal, depth))
            }
            Shape::Box {
                centre,
                rotation,
                half,
                entry,
            } => {
                let u = rotation.inverse_transform_vector(&(x - *centre));
                if (0..3).any(|a| u[a].abs() >= half[a]) {
                    *entry = None;
                    return None;
                }
                let depth_of =
                    |f: BoxFace| half[f.axis] - if f.positive { u[f.axis] } else { -u[f.axis] };
                let face = *entry.get_or_insert_with(|| {
                    // Just entered: through the nearest face (the one crossed,
                    // for any step shorter than the box).
                    let mut best = BoxFace {
                        axis: 0,
                        positive: true,
                    };
                    let mut best_depth = f64::INFINITY;
                    for axis in 0..3 {
                        for positive in [true, false] {
                            let f = BoxFace { axis, positive };
                            let d = depth_of(f);
                            if d < best_depth {
                                best_depth = d;
                                best = f;
                            }
                        }
                    }
                    best
                });
                let mut local = Vector3::zeros();
                local[face.axis] = if face.positive { 1.0 } else { -1.0 };
                Some((*rotation * local, depth_of(face)))
            }
        }
    }
}

/// All surfaces of the scenario.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ContactWorld {
    surfaces: Vec<Surface>,
}

impl ContactWorld {
    /// Places every configured surface; `mrf_start` is the MRF origin in CRF
    /// at the start pose (anchor of `gap_m` planes).
    pub fn new(configs: &[SurfaceConfig], mrf_start: &Vector3<f64>) -> Self {
        Self {
            surfaces: configs.iter().map(|c| Surface::new(c, mrf_start)).collect(),
        }
    }

    /// The surfaces, in scenario order.
    pub fn surfaces(&self) -> &[Surface] {
        &self.surfaces
    }

    /// Contact forces on the tool at position `x` moving at `v` (both CRF).
    ///
    /// `mobility` is the tool point's inverse effective mass in CRF,
    /// J M⁻¹ Jᵀ (m/s² per N), and `h` the integration step that will apply
    /// the force: with them, the friction damping is capped so that one step
    /// never reverses the sliding velocity (explicit integration of the steep
    /// regularised law would otherwise go unstable). `None` evaluates the
    /// friction law uncapped.
    pub fn evaluate(
        &mut self,
        x: &Vector3<f64>,
        v: &Vector3<f64>,
        mobility: Option<(&Matrix3<f64>, f64)>,
    ) -> ContactSample {
        let mut out = ContactSample::default();
        for (i, s) in self.surfaces.iter_mut().enumerate() {
            let Some((n, depth)) = s.penetration(x) else {
                continue;
            };
            let depth_rate = -v.dot(&n);
            let f_n = (s.stiffness * depth + s.damping * depth_rate).max(0.0);
            let v_t = v - v.dot(&n) * n;
            let speed = v_t.norm();
            let mut c_f = s.friction * f_n / (speed * speed + s.friction_velocity.powi(2)).sqrt();
            if let Some((m_inv, h)) = mobility
                && speed > 0.0
            {
                let t = v_t / speed;
                let m_t = t.dot(&(m_inv * t));
                if m_t > 0.0 && h > 0.0 {
                    c_f = c_f.min(0.5 / (h * m_t));
                }
            }
            let f_t = -c_f * v_t;
            out.force_on_tool += f_n * n + f_t;
            out.normal_force += f_n;
            out.friction_force += f_t.norm();
            out.contacts += 1;
            if depth > out.penetration {
                out.penetration = depth;
                out.deepest = Some(i);
            }
        }
        out
    }
}
