//! 6-DOF rigid-body and hydrodynamic model of the BlueROV2 in Fossen's form
//!
//! ```text
//! M_RB ν̇ + C_RB(ν) ν + M_A ν̇_r + C_A(ν_r) ν_r + D(ν_r) ν_r + g(η) = τ,   ν_r = ν − ν_c
//! ```
//!
//! with rigid-body mass and inertia (about the CG at `r_g`), diagonal added mass, the
//! rigid-body Coriolis matrix in its linear-velocity-independent form and the added-mass
//! Coriolis matrix on the velocity relative to the water, linear plus quadratic damping on
//! that relative velocity, and weight and buoyancy acting at their centres. The added-mass
//! Munk moments are scaled by `hydrodynamics.munk_moment_factor` (potential flow
//! overestimates them for the bluff frame; at full strength the published coefficients
//! pitch the vehicle over above about 0.9 m/s). For an
//! irrotational current that is constant in the earth frame ν̇_c = [−ω × v_c; 0] (Fossen
//! 2011, §10.3), so the state keeps the absolute velocity and the current enters exactly.
//!
//! Buoyancy fades out smoothly as the centre of buoyancy rises through the surface (over
//! one hull height), so the vehicle floats at the depth where immersed buoyancy equals its
//! weight; above the surface there is none. The floor is a hard stop: the hull's bottom is
//! clamped to it and the velocity into it removed.
//!
//! τ comes from the six thrusters' delivered thrusts (first-order states, see
//! [`crate::model::thrusters`]) through the geometry in the parameters: force `T_i·d_i` at `r_i`.
//! Kinematics: position in NED, attitude as a unit quaternion body (FRD) → NED. The step is
//! fixed-step RK4 over all 19 states (position, quaternion, velocity, thrusts), a pure
//! function of its inputs that never reads a clock and never allocates.

use nalgebra::{Matrix3, Matrix6, Quaternion, UnitQuaternion, Vector3, Vector6};

use crate::model::battery::BatteryParams;
use crate::model::environment::EnvSample;
use crate::model::params::VehicleParams;
use crate::model::thrusters::{T200Params, steady_thrust_n};

/// The vehicle's dynamic state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Position of the body origin (the CG by default) in the earth frame, m (NED).
    pub pos_ned_m: Vector3<f64>,
    /// Attitude: rotation body (FRD) → earth (NED).
    pub att: UnitQuaternion<f64>,
    /// Body-frame velocity u v w (m/s) and angular rate p q r (rad/s).
    pub vel_body: Vector6<f64>,
    /// Thrust actually delivered by each thruster, N (first-order states).
    pub thrust_n: [f64; 6],
}

impl Default for VehicleState {
    fn default() -> Self {
        Self::at_rest(Vector3::zeros(), 0.0)
    }
}

impl VehicleState {
    /// Level, motionless, thrusters idle, at `pos_ned_m` heading `yaw_rad`.
    pub fn at_rest(pos_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            pos_ned_m,
            att: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            vel_body: Vector6::zeros(),
            thrust_n: [0.0; 6],
        }
    }

    /// (roll, pitch, yaw) in rad, aerospace Z-Y-X convention.
    pub fn euler_rad(&self) -> (f64, f64, f64) {
        self.att.euler_angles()
    }

    pub fn roll_rad(&self) -> f64 {
        self.euler_rad().0
    }

    pub fn pitch_rad(&self) -> f64 {
        self.euler_rad().1
    }

    /// Heading, rad in −π..π (0 = north, positive clockwise seen from above).
    pub fn yaw_rad(&self) -> f64 {
        self.euler_rad().2
    }

    /// Linear velocity in the body frame, m/s.
    pub fn vel_body_mps(&self) -> Vector3<f64> {
        self.vel_body.fixed_rows::<3>(0).into_owned()
    }

    /// Angular rate in the body frame (p, q, r), rad/s.
    pub fn rate_body_rps(&self) -> Vector3<f64> {
        self.vel_body.fixed_rows::<3>(3).into_owned()
    }

    /// Linear velocity in the earth frame, m/s (NED).
    pub fn vel_ned_mps(&self) -> Vector3<f64> {
        self.att * self.vel_body_mps()
    }

    /// Depth of the body origin below z = 0, m (negative above).
    pub fn depth_m(&self) -> f64 {
        self.pos_ned_m.z
    }
}

/// Fraction of full buoyancy, 0..1, when the centre of buoyancy is `depth_cb_m` below the
/// surface: smoothstep over one hull height centred on the surface (C¹, monotone).
#[inline]
pub fn immersion_fraction(depth_cb_m: f64, height_m: f64) -> f64 {
    let x = (depth_cb_m / height_m + 0.5).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The RK4 state as a flat bundle (quaternion not normalised between stages).
#[derive(Clone, Copy)]
struct X {
    p: Vector3<f64>,
    q: Quaternion<f64>,
    nu: Vector6<f64>,
    t: [f64; 6],
}

impl X {
    #[inline]
    fn plus(&self, k: &X, h: f64) -> X {
        let mut t = self.t;
        for (ti, ki) in t.iter_mut().zip(k.t.iter()) {
            *ti += h * ki;
        }
        X {
            p: self.p + k.p * h,
            q: self.q + k.q * h,
            nu: self.nu + k.nu * h,
            t,
        }
    }
}

/// Everything the step needs, precomputed once from [`VehicleParams`].
#[derive(Debug, Clone)]
pub struct Model {
    mass_kg: f64,
    /// Rigid-body inertia about the body origin, kg·m².
    inertia_o: Matrix3<f64>,
    r_g: Vector3<f64>,
    r_b: Vector3<f64>,
    added_lin: Vector3<f64>,
    added_rot: Vector3<f64>,
    munk_factor: f64,
    lin_damping: Vector6<f64>,
    quad_damping: Vector6<f64>,
    weight_n: f64,
    buoyancy_n: f64,
    height_m: f64,
    /// Column i: [d_i; r_i × d_i], the wrench of 1 N of thruster i.
    allocation: Matrix6<f64>,
    mass_matrix: Matrix6<f64>,
    mass_inv: Matrix6<f64>,
    /// Each thruster's table: `[t200]` with that thruster's overrides.
    t200: [T200Params; 6],
    /// Each thruster's factor on its table's thrust (`thrusters[i].gain`).
    gain: [f64; 6],
    /// 1 / each thruster's time constant, 1/s.
    inv_tc: [f64; 6],
    /// The battery and the full forward thrust its current is charged against, N.
    battery: Option<(BatteryParams, f64)>,
    /// Default step, s.
    dt_s: f64,
}

impl Model {
    /// Builds the model. `p` should have passed [`VehicleParams::validate`] (as anything
    /// from [`crate::model::params::load`] has); panics if the mass matrix is singular.
    pub fn new(p: &VehicleParams) -> Self {
        let rb = &p.rigid_body;
        let m = rb.mass_kg;
        let r_g = Vector3::from(rb.r_g_m);
        let s_rg = r_g.cross_matrix();
        let inertia_g = Matrix3::from_diagonal(&Vector3::from(rb.inertia_kg_m2));
        // Parallel-axis theorem: inertia about the body origin (Fossen eq. 3.37).
        let inertia_o = inertia_g - m * s_rg * s_rg;
        let h = &p.hydrodynamics;
        let mut mass_matrix = Matrix6::zeros();
        mass_matrix
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * m));
        mass_matrix
            .fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-m * s_rg));
        mass_matrix
            .fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(m * s_rg));
        mass_matrix
            .fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&inertia_o);
        for i in 0..6 {
            mass_matrix[(i, i)] += h.added_mass[i];
        }
        let mass_inv = mass_matrix
            .try_inverse()
            .expect("mass matrix M_RB + M_A must be invertible (positive mass and inertia)");
        let mut allocation = Matrix6::zeros();
        for (i, t) in p.thrusters.iter().enumerate() {
            let d = Vector3::from(t.direction).normalize();
            let r = Vector3::from(t.position_m);
            let mo = r.cross(&d);
            allocation.fixed_view_mut::<3, 1>(0, i).copy_from(&d);
            allocation.fixed_view_mut::<3, 1>(3, i).copy_from(&mo);
        }
        Self {
            mass_kg: m,
            inertia_o,
            r_g,
            r_b: Vector3::from(rb.r_b_m),
            added_lin: Vector3::new(h.added_mass[0], h.added_mass[1], h.added_mass[2]),
            added_rot: Vector3::new(h.added_mass[3], h.added_mass[4], h.added_mass[5]),
            munk_factor: h.munk_moment_factor,
            lin_damping: Vector6::from(h.linear_damping),
            quad_damping: Vector6::from(h.quadratic_damping),
            weight_n: p.weight_n(),
            buoyancy_n: p.buoyancy_n(),
            height_m: rb.height_m,
            allocation,
            mass_matrix,
            mass_inv,
            t200: p.thrusters.map(|t| t.t200(&p.t200)),
            gain: p.thrusters.map(|t| t.gain()),
            inv_tc: p.thrusters.map(|t| 1.0 / t.t200(&p.t200).time_constant_s),
            battery: p.battery.map(|b| (b, p.t200.max_forward_thrust_n)),
            dt_s: p.dt_s(),
        }
    }

    /// The integrator step from the parameters (1 / `integrator.rate_hz`), s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// M = M_RB + M_A (about the body origin).
    pub fn mass_matrix(&self) -> &Matrix6<f64> {
        &self.mass_matrix
    }

    /// Full-submersion buoyancy and weight, N.
    pub fn buoyancy_and_weight_n(&self) -> (f64, f64) {
        (self.buoyancy_n, self.weight_n)
    }

    /// Thruster-allocation matrix: column i is the body wrench [force; moment] of 1 N of
    /// thrust on thruster i.
    pub fn allocation(&self) -> &Matrix6<f64> {
        &self.allocation
    }

    /// Steady (bollard) thrust of each thruster for the six PWMs at its table's voltage, N:
    /// its own table (the overrides) times its gain.
    #[inline]
    pub fn steady_thrusts_n(&self, pwm_us: &[u16; 6]) -> [f64; 6] {
        self.steady_thrusts_at_n(pwm_us, 1.0)
    }

    /// `steady_thrusts_n` times a supply factor (the battery's [`Self::supply_scale`]).
    #[inline]
    pub fn steady_thrusts_at_n(&self, pwm_us: &[u16; 6], supply_scale: f64) -> [f64; 6] {
        let mut out = [0.0; 6];
        for i in 0..6 {
            out[i] =
                supply_scale * self.gain[i] * steady_thrust_n(f64::from(pwm_us[i]), &self.t200[i]);
        }
        out
    }

    /// The battery's terminal voltage with the thrusters delivering `thrust_n`, V; `None`
    /// without a `[battery]`.
    #[inline]
    pub fn battery_voltage_v(&self, thrust_n: &[f64; 6]) -> Option<f64> {
        self.battery
            .as_ref()
            .map(|(b, max_n)| b.terminal_voltage_v(thrust_n, *max_n))
    }

    /// Factor on the tables' thrust from the battery's voltage with the thrusters
    /// delivering `thrust_n` (1 without a `[battery]`).
    #[inline]
    pub fn supply_scale(&self, thrust_n: &[f64; 6]) -> f64 {
        match &self.battery {
            Some((b, max_n)) => b.thrust_scale(b.terminal_voltage_v(thrust_n, *max_n)),
            None => 1.0,
        }
    }

    /// Body wrench [force N; moment N·m] of the given thruster thrusts.
    #[inline]
    pub fn thrust_wrench(&self, thrust_n: &[f64; 6]) -> Vector6<f64> {
        self.allocation * Vector6::from(*thrust_n)
    }

    /// Restoring wrench g(η) (Fossen's sign: it appears on the left-hand side) for an
    /// attitude and depth of the body origin below the surface.
    #[inline]
    pub fn restoring(&self, att: &UnitQuaternion<f64>, depth_below_surface_m: f64) -> Vector6<f64> {
        self.restoring_r(
            &att.to_rotation_matrix().into_inner(),
            depth_below_surface_m,
        )
    }

    /// `restoring` with the body → NED rotation matrix.
    #[inline(always)]
    fn restoring_r(&self, r: &Matrix3<f64>, depth_below_surface_m: f64) -> Vector6<f64> {
        // Earth "down" in the body frame is the third row of R.
        let down_body = Vector3::new(r[(2, 0)], r[(2, 1)], r[(2, 2)]);
        let depth_cb = depth_below_surface_m + down_body.dot(&self.r_b);
        let b = self.buoyancy_n * immersion_fraction(depth_cb, self.height_m);
        let f_g = down_body * self.weight_n;
        let f_b = -down_body * b;
        let f = f_g + f_b;
        let mo = self.r_g.cross(&f_g) + self.r_b.cross(&f_b);
        -Vector6::new(f.x, f.y, f.z, mo.x, mo.y, mo.z)
    }

    /// Body accelerations ν̇ for a state with the given delivered thrusts.
    pub fn accelerations(&self, s: &VehicleState, env: &EnvSample) -> Vector6<f64> {
        let x = X {
            p: s.pos_ned_m,
            q: *s.att.quaternion(),
            nu: s.vel_body,
            t: s.thrust_n,
        };
        self.derivative(&x, &s.thrust_n, env).nu
    }

    #[inline(always)]
    fn derivative(&self, x: &X, steady_n: &[f64; 6], env: &EnvSample) -> X {
        // Body → NED rotation of the normalised quaternion (RK4 stages drift off unit norm).
        let r = UnitQuaternion::new_unchecked(x.q / x.q.norm())
            .to_rotation_matrix()
            .into_inner();
        let v = Vector3::new(x.nu[0], x.nu[1], x.nu[2]);
        let w = Vector3::new(x.nu[3], x.nu[4], x.nu[5]);
        let vc = r.tr_mul(&env.current_ned_mps);
        let vr = v - vc;
        let nu_r = Vector6::new(vr.x, vr.y, vr.z, w.x, w.y, w.z);

        let tau = self.allocation * Vector6::from(x.t);
        let g = self.restoring_r(&r, x.p.z - env.surface_z_m);

        // Rigid-body Coriolis, linear-velocity-independent form (Fossen eq. 3.57).
        let m = self.mass_kg;
        let wxv = w.cross(&v);
        let c_rb_f = m * (wxv - w.cross(&self.r_g.cross(&w)));
        let c_rb_m = m * self.r_g.cross(&wxv) + w.cross(&(self.inertia_o * w));
        // Added-mass Coriolis on the relative velocity (Fossen eq. 6.43), the Munk moments
        // v_r × a scaled by `munk_moment_factor` (see its doc).
        let a = self.added_lin.component_mul(&vr);
        let b = self.added_rot.component_mul(&w);
        let c_a_f = w.cross(&a);
        let c_a_m = self.munk_factor * vr.cross(&a) + w.cross(&b);
        // Damping on the relative velocity.
        let d = self.lin_damping.component_mul(&nu_r)
            + self
                .quad_damping
                .component_mul(&nu_r.abs())
                .component_mul(&nu_r);
        // M_A ν̇_c for a current fixed in the earth frame.
        let ma_nuc = self.added_lin.component_mul(&(-w.cross(&vc)));

        let f = Vector3::new(tau[0], tau[1], tau[2]) - c_rb_f - c_a_f + ma_nuc;
        let mo = Vector3::new(tau[3], tau[4], tau[5]) - c_rb_m - c_a_m;
        let rhs = Vector6::new(f.x, f.y, f.z, mo.x, mo.y, mo.z) - d - g;
        let nu_dot = self.mass_inv * rhs;

        let p_dot = r * v;
        let q_dot = x.q * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5;
        let mut t_dot = [0.0; 6];
        for i in 0..6 {
            t_dot[i] = (steady_n[i] - x.t[i]) * self.inv_tc[i];
        }
        X {
            p: p_dot,
            q: q_dot,
            nu: nu_dot,
            t: t_dot,
        }
    }

    /// Advances the state by `dt_s` (one RK4 step) with the PWMs and the environment held
    /// constant over the step; with a battery, its voltage (and so the thrust the ESCs aim
    /// for) is the one the thrust delivered at the start of the step draws.
    pub fn step(
        &self,
        s: &VehicleState,
        pwm_us: &[u16; 6],
        env: &EnvSample,
        dt_s: f64,
    ) -> VehicleState {
        let steady = self.steady_thrusts_at_n(pwm_us, self.supply_scale(&s.thrust_n));
        let x0 = X {
            p: s.pos_ned_m,
            q: *s.att.quaternion(),
            nu: s.vel_body,
            t: s.thrust_n,
        };
        let k1 = self.derivative(&x0, &steady, env);
        let k2 = self.derivative(&x0.plus(&k1, 0.5 * dt_s), &steady, env);
        let k3 = self.derivative(&x0.plus(&k2, 0.5 * dt_s), &steady, env);
        let k4 = self.derivative(&x0.plus(&k3, dt_s), &steady, env);
        let h6 = dt_s / 6.0;
        let x1 = x0
            .plus(&k1, h6)
            .plus(&k2, 2.0 * h6)
            .plus(&k3, 2.0 * h6)
            .plus(&k4, h6);
        let mut out = VehicleState {
            pos_ned_m: x1.p,
            att: UnitQuaternion::new_normalize(x1.q),
            vel_body: x1.nu,
            thrust_n: x1.t,
        };
        self.apply_floor(&mut out, env);
        out
    }

    /// Keeps the hull's bottom (half a height below the origin) on or above the floor and
    /// removes any velocity into it.
    #[inline]
    fn apply_floor(&self, s: &mut VehicleState, env: &EnvSample) {
        let lowest = env.floor_depth_m - 0.5 * self.height_m;
        if s.pos_ned_m.z > lowest {
            s.pos_ned_m.z = lowest;
            let mut v_ned = s.vel_ned_mps();
            if v_ned.z > 0.0 {
                v_ned.z = 0.0;
                let vb = s.att.inverse_transform_vector(&v_ned);
                s.vel_body[0] = vb.x;
                s.vel_body[1] = vb.y;
                s.vel_body[2] = vb.z;
            }
        }
    }
}

/// One RK4 step from parameters (builds a [`Model`] each call: convenient, but for loops
/// build the `Model` once and call [`Model::step`], which is several times faster).
pub fn step(
    s: &VehicleState,
    pwm_us: &[u16; 6],
    p: &VehicleParams,
    env: &EnvSample,
    dt_s: f64,
) -> VehicleState {
    Model::new(p).step(s, pwm_us, env, dt_s)
}

#[cfg(test)]
mod tests;
