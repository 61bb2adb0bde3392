//! The rigid-body plant, paper eq. (1) (equivalently (2)), with a floor at z = 0.
//!
//! Frames: NED world (z down), body XYZ (x forward, z down). Attitude is carried as a
//! unit quaternion `q` (body → world) and body rates Ω, so the plant step needs no
//! trigonometry and has no gimbal singularity; the Euler angles of the paper
//! (ZYX: R = Rz(ψ)·Ry(θ)·Rx(φ)) and their rates η̇ = W⁻¹Ω are extracted on demand
//! for sensors and metrics.
//!
//! Equations integrated (RK4; the perturbation held over one step, the rotor wrench given at the
//! step's start, middle and end, which is exact for the first-order rotor lag of [`MotorLag`]):
//!   m ξ̈ = m g e3 + R f − δξ − C (ξ̇ − w),   f = [0, 0, −u]ᵀ
//!   J Ω̇ = JΩ × Ω + τ − δη
//!   q̇  = ½ q ⊗ (0, Ω)

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use onboard::estimator::{EULER_RATES_MAX_THETA, EulerTrig};
use onboard::law::AttitudeState;
use onboard::mixer::Mixer;
use onboard::pwm::PwmMap;
use onboard::vehicle::VehicleParams;

/// Mass properties and gravity of the rigid body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyParams {
    /// Vehicle mass m [kg].
    pub mass: f64,
    /// Gravitational acceleration g [m/s²] (along +z, NED down).
    pub gravity: f64,
    /// Principal moments of inertia diag(Jxx, Jyy, Jzz) [kg·m²].
    pub inertia: Vector3<f64>,
}

impl RigidBodyParams {
    /// The paper's vehicle (section 4.2): m = 0.616 kg, g = 9.81 m/s²,
    /// J = diag(3.605, 3.721, 7.031)·10⁻³ kg·m².
    pub fn paper() -> Self {
        Self {
            mass: 0.616,
            gravity: 9.81,
            inertia: Vector3::new(3.605e-3, 3.721e-3, 7.031e-3),
        }
    }

    /// The mass properties of an onboard vehicle description.
    pub fn from_vehicle(v: &VehicleParams) -> Self {
        Self {
            mass: v.mass_kg,
            gravity: v.gravity,
            inertia: Vector3::from(v.inertia_kgm2),
        }
    }
}

/// Rotor thrust model and geometry: how the plant turns duties into a body wrench.
pub trait Airframe {
    /// Steady-state thrust [N] of one rotor at `duty` (clipped into 0..1: the ESC saturates).
    fn duty_to_thrust(&self, duty: f64) -> f64;
    /// Total thrust u [N] and body torque τ [N·m] from the four rotor thrusts [N].
    fn unmix(&self, rotor_thrust: &[f64; 4]) -> BodyWrench;

    /// `n` steps of `dt` [s] of `body` under `dist`, the rotors lagging towards `command` [N]
    /// ([`MotorLag`], exact for the held command), each step under the wrench of the lagged
    /// thrusts at the instants RK4 samples ([`RigidBody::step_n_with`]). Provided here so that
    /// the implementation's own `unmix` is called directly (and inlined), not through the
    /// vtable at every stage.
    fn step_lagged(
        &self,
        body: &mut RigidBody,
        lag: &mut MotorLag,
        command: &[f64; 4],
        dist: &DisturbanceWrench,
        dt: f64,
        n: u32,
    ) {
        body.step_n_with(dist, dt, n, || lag.step(command).map(|f| self.unmix(&f)));
    }
}

/// The airframe described by the onboard crate's [`VehicleParams`]: the very same
/// [`PwmMap`] and [`Mixer`] the vehicle software inverts, so an ideal flight closes the
/// loop exactly.
#[derive(Debug, Clone)]
pub struct VehicleAirframe {
    pwm: PwmMap,
    mixer: Mixer,
}

impl VehicleAirframe {
    /// Built from the vehicle description.
    pub fn new(v: &VehicleParams) -> Self {
        Self {
            pwm: v.pwm,
            mixer: Mixer::new(v),
        }
    }
}

impl Airframe for VehicleAirframe {
    fn duty_to_thrust(&self, duty: f64) -> f64 {
        self.pwm.duty_to_thrust(duty)
    }

    #[inline]
    fn unmix(&self, rotor_thrust: &[f64; 4]) -> BodyWrench {
        let (thrust, torque) = self.mixer.unmix(*rotor_thrust);
        BodyWrench { thrust, torque }
    }
}

/// Total thrust and body torque actually produced by the rotors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyWrench {
    /// Total thrust u [N], acting along body −z.
    pub thrust: f64,
    /// Body torque τ = (τφ, τθ, τψ) [N·m].
    pub torque: Vector3<f64>,
}

/// External perturbation as it enters eq. (1): subtracted from the forces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DisturbanceWrench {
    /// δξ, world (NED) frame [N].
    pub force: Vector3<f64>,
    /// δη, body frame [N·m].
    pub torque: Vector3<f64>,
}

/// Kinematic state of the rigid body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidState {
    /// Position ξ in NED [m].
    pub pos: Vector3<f64>,
    /// Velocity ξ̇ in NED [m/s].
    pub vel: Vector3<f64>,
    /// Attitude, body → world, kept at unit norm.
    pub q: Quaternion<f64>,
    /// Body angular rate Ω = (p, q, r) [rad/s].
    pub omega: Vector3<f64>,
}

impl RigidState {
    /// At rest at `pos` with yaw `psi` [rad], level.
    pub fn at_rest(pos: Vector3<f64>, psi: f64) -> Self {
        let half = 0.5 * psi;
        Self {
            pos,
            vel: Vector3::zeros(),
            q: Quaternion::new(half.cos(), 0.0, 0.0, half.sin()),
            omega: Vector3::zeros(),
        }
    }

    /// The attitude as a unit quaternion.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::new_normalize(self.q)
    }

    /// Euler angles (ZYX) from the quaternion and rates η̇ = W⁻¹ Ω.
    pub fn euler(&self) -> AttitudeState {
        self.euler_and_trig().0
    }

    /// [`Self::euler`] and the sines and cosines of its φ and θ (for W, [`w_times_with`]).
    pub fn euler_and_trig(&self) -> (AttitudeState, EulerTrig) {
        let (w, x, y, z) = (self.q.w, self.q.i, self.q.j, self.q.k);
        let phi = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        let theta = (2.0 * (w * y - x * z)).clamp(-1.0, 1.0).asin();
        let psi = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        let trig = EulerTrig::new(phi, theta);
        let [phi_rate, theta_rate, psi_rate] = trig.rates(self.omega.into());
        let att = AttitudeState {
            phi,
            theta,
            psi,
            phi_rate,
            theta_rate,
            psi_rate,
        };
        (att, trig)
    }

    /// Cosine of the tilt angle (angle between body z and world z): R₃₃.
    pub fn cos_tilt(&self) -> f64 {
        let (x, y) = (self.q.i, self.q.j);
        1.0 - 2.0 * (x * x + y * y)
    }
}

/// η̇ = W⁻¹(φ, θ) Ω: the onboard estimator's map (one copy in the workspace), on nalgebra vectors.
///
/// Singular at |θ| = π/2 (Assumption 1); the plant itself never uses it.
#[inline]
pub fn euler_rates(phi: f64, theta: f64, omega: &Vector3<f64>) -> Vector3<f64> {
    onboard::estimator::euler_rates(phi, theta, (*omega).into()).into()
}

/// W(φ, θ) applied to a vector: Ω = W η̇.
pub fn w_times(phi: f64, theta: f64, eta_dot: &Vector3<f64>) -> Vector3<f64> {
    w_times_sc(phi.sin_cos(), theta.sin_cos(), eta_dot)
}

/// [`w_times`] at the angles of `trig`, with its sines and cosines (the same bits, two
/// `sin_cos` fewer); beyond ±[`EULER_RATES_MAX_THETA`], where `trig` holds those of the clamped
/// θ, they are computed afresh.
pub fn w_times_with(trig: &EulerTrig, eta_dot: &Vector3<f64>) -> Vector3<f64> {
    let (phi, theta) = trig.angles();
    if theta.abs() <= EULER_RATES_MAX_THETA {
        let (sc_phi, sc_theta) = trig.sin_cos();
        w_times_sc(sc_phi, sc_theta, eta_dot)
    } else {
        w_times(phi, theta, eta_dot)
    }
}

#[inline]
fn w_times_sc((sp, cp): (f64, f64), (st, ct): (f64, f64), eta_dot: &Vector3<f64>) -> Vector3<f64> {
    let (a, b, c) = (eta_dot.x, eta_dot.y, eta_dot.z);
    Vector3::new(a - st * c, cp * b + ct * sp * c, -sp * b + ct * cp * c)
}

/// Inputs frozen over one integration step, pre-divided by m and J.
#[derive(Debug, Clone, Copy)]
struct StepInputs {
    /// u/m [m/s²].
    thrust_per_mass: f64,
    /// g e3 − δξ/m [m/s²].
    accel_external: Vector3<f64>,
    /// J⁻¹(τ − δη) [rad/s²].
    ang_accel_input: Vector3<f64>,
    /// Linear drag C/m per world axis [1/s]; `None` (no drag) keeps the drag-free arithmetic.
    drag: Option<Drag>,
}

/// State-dependent linear drag, world frame: the force −C (ξ̇ − w).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drag {
    /// C/m per world axis (N, E, D) [1/s] inside the integrator; C [N·s/m] in [`RigidBody::set_drag`].
    pub per_mass: Vector3<f64>,
    /// Wind velocity w (N, E, D) [m/s].
    pub wind: Vector3<f64>,
}

/// The rigid body (1) plus the floor.
#[derive(Debug, Clone)]
pub struct RigidBody {
    params: RigidBodyParams,
    /// 1/m [1/kg], kept so the plant step does not divide.
    inv_mass: f64,
    inv_inertia: Vector3<f64>,
    state: RigidState,
    on_floor: bool,
    floor_enabled: bool,
    drag: Option<Drag>,
}

impl RigidBody {
    /// A body at `state`, resting on the floor if it is at or below z = 0 and still.
    pub fn new(params: RigidBodyParams, state: RigidState) -> Self {
        let on_floor = state.pos.z >= 0.0 && state.vel.z >= 0.0;
        Self {
            params,
            inv_mass: 1.0 / params.mass,
            inv_inertia: params.inertia.map(|j| 1.0 / j),
            state,
            on_floor,
            floor_enabled: true,
            drag: None,
        }
    }

    /// Linear drag C per world axis (N, E, D) [N·s/m] against the air moving at `wind` [m/s]:
    /// the force −C (ξ̇ − w) in (1), evaluated at every RK4 stage. All-zero C removes it.
    pub fn set_drag(&mut self, c_n_s_m: Vector3<f64>, wind: Vector3<f64>) {
        self.drag = (c_n_s_m != Vector3::zeros()).then(|| Drag {
            per_mass: c_n_s_m * self.inv_mass,
            wind,
        });
    }

    /// Removes the floor (for free-flight tests such as a tumble or a free fall).
    pub fn without_floor(mut self) -> Self {
        self.floor_enabled = false;
        self.on_floor = false;
        self
    }

    /// Current state.
    pub fn state(&self) -> &RigidState {
        &self.state
    }

    /// Mass properties.
    pub fn params(&self) -> &RigidBodyParams {
        &self.params
    }

    /// True while the vehicle rests on the floor.
    pub fn on_floor(&self) -> bool {
        self.on_floor
    }

    /// Advances by `dt` [s] with the rotor wrench and the perturbation held constant.
    pub fn step(&mut self, input: &BodyWrench, dist: &DisturbanceWrench, dt: f64) {
        let inputs = self.step_inputs(input, dist);
        self.advance(&[inputs; 3], dt);
    }

    /// Advances by `dt` [s] under the perturbation held constant and a rotor wrench that varies
    /// over the step, given at its start, its middle and its end (the instants RK4 samples).
    pub fn step_staged(&mut self, wrench: &[BodyWrench; 3], dist: &DisturbanceWrench, dt: f64) {
        let inputs = wrench.map(|w| self.step_inputs(&w, dist));
        self.advance(&inputs, dt);
    }

    /// [`Self::step`] `n` times with the same wrench and perturbation (the lockstep holds
    /// both over a millisecond when the motors have no lag): the same arithmetic, bit for
    /// bit, with the inputs scaled once instead of `n` times and, in flight, the state kept
    /// in the integrator's flat form from one step to the next.
    pub fn step_n(&mut self, input: &BodyWrench, dist: &DisturbanceWrench, dt: f64, n: u32) {
        let inputs = [self.step_inputs(input, dist); 3];
        self.run_n(dt, n, || inputs);
    }

    /// [`Self::step_staged`] `n` times under the same perturbation with the staged wrench of
    /// each step from `next_wrench`, called once per step in order (the lagged rotors): the
    /// same arithmetic, bit for bit, with the perturbation scaled once and the state kept in the
    /// integrator's flat form between steps in flight.
    pub fn step_n_with(
        &mut self,
        dist: &DisturbanceWrench,
        dt: f64,
        n: u32,
        mut next_wrench: impl FnMut() -> [BodyWrench; 3],
    ) {
        let base = self.step_inputs(&BodyWrench::default(), dist);
        let inv_m = self.inv_mass;
        let inv_j = self.inv_inertia;
        self.run_n(dt, n, || {
            next_wrench().map(|w| StepInputs {
                thrust_per_mass: w.thrust * inv_m,
                ang_accel_input: (w.torque - dist.torque).component_mul(&inv_j),
                ..base
            })
        });
    }

    /// `n` steps, `next` giving the staged inputs of each just before it (floor contact
    /// decided step by step, as in [`Self::step`]).
    #[inline(always)]
    fn run_n(&mut self, dt: f64, n: u32, mut next: impl FnMut() -> [StepInputs; 3]) {
        let mut left = n;
        while left > 0 {
            if self.on_floor {
                // Take-off and contact are decided step by step, as in `step`.
                self.advance(&next(), dt);
                left -= 1;
                continue;
            }
            let mut s = to_flat(&self.state);
            while left > 0 {
                s = self.rk4_flat(&s, &next(), dt);
                left -= 1;
                if self.floor_enabled && s[XI + 2] >= 0.0 {
                    break;
                }
            }
            self.state = from_flat(&s);
            if self.floor_enabled && self.state.pos.z >= 0.0 {
                self.touch_down();
            }
        }
    }

    fn step_inputs(&self, input: &BodyWrench, dist: &DisturbanceWrench) -> StepInputs {
        let inv_m = self.inv_mass;
        StepInputs {
            thrust_per_mass: input.thrust * inv_m,
            accel_external: Vector3::new(0.0, 0.0, self.params.gravity) - dist.force * inv_m,
            ang_accel_input: (input.torque - dist.torque).component_mul(&self.inv_inertia),
            drag: self.drag,
        }
    }

    /// One step under the inputs at its start, middle and end.
    #[inline(always)]
    fn advance(&mut self, inputs: &[StepInputs; 3], dt: f64) {
        if self.on_floor {
            // Resting on the legs: the floor takes any net downward force and friction
            // any sideways force or torque, so nothing moves until thrust lifts it (judged
            // on the thrust at the end of the step).
            let end = &inputs[2];
            let az = end.accel_external.z - self.state.cos_tilt() * end.thrust_per_mass;
            if az >= 0.0 {
                return;
            }
            self.on_floor = false;
        }
        self.rk4(inputs, dt);
        if self.floor_enabled && self.state.pos.z >= 0.0 {
            self.touch_down();
        }
    }

    /// Contact with the floor: stop dead, settle level on the legs, keep the heading.
    fn touch_down(&mut self) {
        let psi = self.state.euler().psi;
        let pos = Vector3::new(self.state.pos.x, self.state.pos.y, 0.0);
        self.state = RigidState::at_rest(pos, psi);
        self.on_floor = true;
    }

    fn rk4(&mut self, u: &[StepInputs; 3], dt: f64) {
        self.state = from_flat(&self.rk4_flat(&to_flat(&self.state), u, dt));
    }

    /// One RK4 step of the flat state under the inputs at the start, middle and end of the
    /// step (`u[0]`, `u[1]`, `u[2]`), the quaternion renormalised.
    #[inline(always)]
    fn rk4_flat(&self, s0: &Flat, u: &[StepInputs; 3], dt: f64) -> Flat {
        // The stage combinations are plain element-wise loops the compiler vectorises two
        // lanes at a time; this is the simulator's hot path.
        let j = [
            self.params.inertia.x,
            self.params.inertia.y,
            self.params.inertia.z,
        ];
        let ji = [self.inv_inertia.x, self.inv_inertia.y, self.inv_inertia.z];
        let stage = |d: &Flat, h: f64| {
            let mut s = *s0;
            for (si, di) in s.iter_mut().zip(d) {
                *si += h * di;
            }
            s
        };
        let k1 = flat_deriv(s0, &u[0], &j, &ji);
        let k2 = flat_deriv(&stage(&k1, 0.5 * dt), &u[1], &j, &ji);
        let k3 = flat_deriv(&stage(&k2, 0.5 * dt), &u[1], &j, &ji);
        let k4 = flat_deriv(&stage(&k3, dt), &u[2], &j, &ji);
        let h6 = dt / 6.0;
        let mut s = *s0;
        for i in 0..FLAT_LEN {
            s[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        let n =
            (s[Q] * s[Q] + s[Q + 1] * s[Q + 1] + s[Q + 2] * s[Q + 2] + s[Q + 3] * s[Q + 3]).sqrt();
        let inv_n = 1.0 / n;
        for v in &mut s[Q..Q + 4] {
            *v *= inv_n;
        }
        s
    }
}

fn to_flat(st: &RigidState) -> Flat {
    [
        st.q.w, st.q.i, st.q.j, st.q.k, st.omega.x, st.omega.y, st.omega.z, 0.0, st.vel.x,
        st.vel.y, st.vel.z, 0.0, st.pos.x, st.pos.y, st.pos.z, 0.0,
    ]
}

fn from_flat(s: &Flat) -> RigidState {
    RigidState {
        pos: Vector3::new(s[XI], s[XI + 1], s[XI + 2]),
        vel: Vector3::new(s[V], s[V + 1], s[V + 2]),
        q: Quaternion::new(s[Q], s[Q + 1], s[Q + 2], s[Q + 3]),
        omega: Vector3::new(s[W], s[W + 1], s[W + 2]),
    }
}

/// [`RigidState`] flattened for the integrator: [q(w,x,y,z), Ω, 0, ξ̇, 0, ξ, 0]. Each group starts
/// on an even index and the padding stays 0 (0 + h·0), so the element-wise stage sums pair up
/// into two-lane SSE2 operations that never straddle two groups (a 1 % cut in instructions per
/// flight); the arithmetic per element is that of the unpadded state, bit for bit.
type Flat = [f64; FLAT_LEN];
const FLAT_LEN: usize = 16;
/// Where q, Ω, ξ̇ and ξ start in [`Flat`].
const Q: usize = 0;
const W: usize = 4;
const V: usize = 8;
const XI: usize = 12;

/// Right-hand side of (1) and the quaternion kinematics on the flat state.
#[inline(always)]
fn flat_deriv(s: &Flat, u: &StepInputs, j: &[f64; 3], ji: &[f64; 3]) -> Flat {
    let (w, x, y, z) = (s[Q], s[Q + 1], s[Q + 2], s[Q + 3]);
    let (p, q, r) = (s[W], s[W + 1], s[W + 2]);
    let (vx, vy, vz) = (s[V], s[V + 1], s[V + 2]);
    let tm = u.thrust_per_mass;
    let (ae, aa) = (&u.accel_external, &u.ang_accel_input);
    // Body z axis in world coordinates (third column of R(q)).
    let bz = [
        2.0 * (x * z + w * y),
        2.0 * (y * z - w * x),
        1.0 - 2.0 * (x * x + y * y),
    ];
    // JΩ × Ω
    let (jp, jq, jr) = (j[0] * p, j[1] * q, j[2] * r);
    let g = [jq * r - jr * q, jr * p - jp * r, jp * q - jq * p];
    let mut acc = [ae.x - bz[0] * tm, ae.y - bz[1] * tm, ae.z - bz[2] * tm];
    if let Some(d) = &u.drag {
        acc[0] -= d.per_mass.x * (vx - d.wind.x);
        acc[1] -= d.per_mass.y * (vy - d.wind.y);
        acc[2] -= d.per_mass.z * (vz - d.wind.z);
    }
    [
        -0.5 * (x * p + y * q + z * r),
        0.5 * (w * p + y * r - z * q),
        0.5 * (w * q + z * p - x * r),
        0.5 * (w * r + x * q - y * p),
        g[0] * ji[0] + aa.x,
        g[1] * ji[1] + aa.y,
        g[2] * ji[2] + aa.z,
        0.0,
        acc[0],
        acc[1],
        acc[2],
        0.0,
        vx,
        vy,
        vz,
        0.0,
    ]
}

/// First-order lag per rotor, τm ḟ = c − f, under a command c held over each step: exact,
/// f(t) = c + (f0 − c)·e^(−t/τm), sampled at the step's start, middle and end for RK4.
#[derive(Debug, Clone, Copy)]
pub struct MotorLag {
    /// e^(−dt/(2τm)) and e^(−dt/τm); both 0 when τm = 0 (no lag).
    decay_half: f64,
    decay: f64,
    /// Weight of the previous thrust at the step's start: 1, or 0 without lag (the thrust
    /// jumps to the command at once).
    keep: f64,
    thrust: [f64; 4],
}

impl MotorLag {
    /// A lag with time constant `tau_s` [s] stepped every `dt` [s]; `tau_s` = 0 passes
    /// commands through unchanged.
    pub fn new(tau_s: f64, dt: f64) -> Self {
        let (decay_half, decay, keep) = if tau_s > 0.0 {
            ((-0.5 * dt / tau_s).exp(), (-dt / tau_s).exp(), 1.0)
        } else {
            (0.0, 0.0, 0.0)
        };
        Self {
            decay_half,
            decay,
            keep,
            thrust: [0.0; 4],
        }
    }

    /// Advances one step towards `command` [N]: the rotor thrusts [N] at the step's start,
    /// middle and end (the last is the new state).
    #[inline]
    pub fn step(&mut self, command: &[f64; 4]) -> [[f64; 4]; 3] {
        let mut out = [[0.0; 4]; 3];
        for (i, (t, c)) in self.thrust.iter_mut().zip(command).enumerate() {
            let gap = *t - c;
            out[0][i] = c + gap * self.keep;
            out[1][i] = c + gap * self.decay_half;
            *t = c + gap * self.decay;
            out[2][i] = *t;
        }
        out
    }

    /// Current rotor thrusts [N].
    pub fn thrust(&self) -> [f64; 4] {
        self.thrust
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-4;

    fn no_gravity() -> RigidBodyParams {
        RigidBodyParams {
            gravity: 0.0,
            ..RigidBodyParams::paper()
        }
    }

    fn energy_and_momentum(body: &RigidBody) -> (f64, Vector3<f64>) {
        let s = body.state();
        let j = body.params().inertia;
        let j_omega = s.omega.component_mul(&j);
        (0.5 * s.omega.dot(&j_omega), s.attitude() * j_omega)
    }

    #[test]
    fn torque_free_tumble_conserves_energy_and_world_momentum() {
        let mut s = RigidState::at_rest(Vector3::zeros(), 0.3);
        // Spin near the unstable intermediate axis so the body really tumbles.
        s.omega = Vector3::new(0.4, 6.0, 0.9);
        let mut body = RigidBody::new(no_gravity(), s).without_floor();
        let (e0, h0) = energy_and_momentum(&body);
        let start_att = body.state().attitude();
        for _ in 0..200_000 {
            body.step(&BodyWrench::default(), &DisturbanceWrench::default(), DT);
        }
        let (e1, h1) = energy_and_momentum(&body);
        assert!(((e1 - e0) / e0).abs() < 1e-9, "energy drift {e0} -> {e1}");
        assert!(
            (h1 - h0).norm() / h0.norm() < 1e-9,
            "momentum drift {h0} -> {h1}"
        );
        // It did tumble: the attitude moved far from the start.
        assert!(start_att.angle_to(&body.state().attitude()) > 0.5);
        assert!(body.state().pos.norm() < 1e-12);
    }

    #[test]
    fn step_n_is_n_steps_bit_for_bit() {
        // Take-off from the floor, flight with a tumble, and a touch-down, all inside the
        // batches: step_n must reproduce `step` exactly through each.
        let params = RigidBodyParams::paper();
        let start = RigidState::at_rest(Vector3::new(0.1, -0.2, 0.0), 0.4);
        let (mut a, mut b) = (RigidBody::new(params, start), RigidBody::new(params, start));
        let dist = DisturbanceWrench {
            force: Vector3::new(0.01, -0.02, 0.03),
            torque: Vector3::new(1e-4, 0.0, 2e-4),
        };
        let bits = |s: &RigidState| {
            let f = to_flat(s);
            f.map(f64::to_bits)
        };
        let (mut took_off, mut landed) = (false, false);
        for k in 0..3000 {
            // Climb for 0.1 s, then cut the thrust and fall back.
            let thrust = if k < 100 {
                2.0 * params.mass * params.gravity
            } else {
                0.0
            };
            let input = BodyWrench {
                thrust,
                torque: Vector3::new(2e-4, -1e-4, 0.0),
            };
            for _ in 0..10 {
                a.step(&input, &dist, DT);
            }
            b.step_n(&input, &dist, DT, 10);
            assert_eq!(bits(a.state()), bits(b.state()), "tick {k}");
            assert_eq!(a.on_floor(), b.on_floor());
            took_off |= !a.on_floor();
            landed |= took_off && a.on_floor();
        }
        assert!(took_off && landed);
    }

    #[test]
    fn step_n_with_is_n_steps_bit_for_bit() {
        // The lagged-rotor path: a wrench that changes within and between the steps (a motor
        // lag towards a command that steps up, then cuts), through take-off, flight and
        // touch-down.
        let v = VehicleParams::paper();
        let (params, frame) = (RigidBodyParams::paper(), VehicleAirframe::new(&v));
        let start = RigidState::at_rest(Vector3::new(0.1, -0.2, 0.0), 0.4);
        let (mut a, mut b) = (RigidBody::new(params, start), RigidBody::new(params, start));
        let (mut lag_a, mut lag_b) = (MotorLag::new(0.02, DT), MotorLag::new(0.02, DT));
        let dist = DisturbanceWrench {
            force: Vector3::new(0.01, -0.02, 0.03),
            torque: Vector3::new(1e-4, 0.0, 2e-4),
        };
        let bits = |s: &RigidState| to_flat(s).map(f64::to_bits);
        let (mut took_off, mut landed) = (false, false);
        for k in 0..3000 {
            let rotor = if k < 150 { 3.0 } else { 0.0 };
            let command = [rotor, 1.01 * rotor, rotor, 0.99 * rotor];
            for _ in 0..10 {
                let input = lag_a.step(&command).map(|f| frame.unmix(&f));
                a.step_staged(&input, &dist, DT);
            }
            b.step_n_with(&dist, DT, 10, || {
                lag_b.step(&command).map(|f| frame.unmix(&f))
            });
            assert_eq!(bits(a.state()), bits(b.state()), "tick {k}");
            assert_eq!(a.on_floor(), b.on_floor());
            took_off |= !a.on_floor();
            landed |= took_off && a.on_floor();
        }
        assert!(took_off && landed);
    }

    /// 10 s of free flight (no floor) of the paper vehicle with a 20 ms rotor lag under a
    /// command held over each millisecond: hover thrust per rotor ± 5 % sinusoids of 3, 5, 7
    /// and 11 Hz (open loop, so the body tumbles and falls away: 191 m from the start at the
    /// end), stepped with `n` plant steps per millisecond; `end_only` applies each step's
    /// end-of-step thrust over the whole step (the scheme before the exact lag).
    fn open_loop_flight(n: u32, end_only: bool) -> RigidState {
        let v = VehicleParams::paper();
        let (params, frame) = (RigidBodyParams::paper(), VehicleAirframe::new(&v));
        let start = RigidState::at_rest(Vector3::new(0.0, 0.0, -1.0), 0.3);
        let mut body = RigidBody::new(params, start).without_floor();
        let dt = 1e-3 / f64::from(n);
        let mut lag = MotorLag::new(0.02, dt);
        let hover = params.mass * params.gravity / 4.0;
        let dist = DisturbanceWrench::default();
        for k in 0..10_000 {
            let t = k as f64 * 1e-3;
            let command = [3.0, 5.0, 7.0, 11.0]
                .map(|f: f64| hover * (1.0 + 0.05 * (2.0 * std::f64::consts::PI * f * t).sin()));
            body.step_n_with(&dist, dt, n, || {
                let f = lag.step(&command);
                let f = if end_only { [f[2]; 3] } else { f };
                f.map(|f| frame.unmix(&f))
            });
        }
        *body.state()
    }

    #[test]
    fn one_step_per_millisecond_with_the_exact_lag_matches_a_100_khz_plant() {
        let reference = open_loop_flight(100, false);
        let err = |s: &RigidState| {
            (
                (s.pos - reference.pos).norm(),
                UnitQuaternion::new_normalize(s.q).angle_to(&reference.attitude()),
            )
        };
        // Measured: 1 step per ms 1.43e-8 m and 1.68e-10 rad, 2 steps 8.36e-10 m and
        // 9.98e-12 rad (÷ 17: fourth order); the end-of-step lag at 10 kHz (the plant before
        // the exact lag) 4.61e-3 m and 8.31e-7 rad, at 100 kHz still 4.61e-4 m (first order).
        let (dp, da) = err(&open_loop_flight(1, false));
        assert!(dp < 2e-8 && da < 2e-10, "1 step: {dp:e} m, {da:e} rad");
        let (dp, da) = err(&open_loop_flight(2, false));
        assert!(dp < 1e-9 && da < 1.2e-11, "2 steps: {dp:e} m, {da:e} rad");
        let (dp, da) = err(&open_loop_flight(10, true));
        assert!(
            dp > 4e-3 && da > 7e-7,
            "end-of-step lag: {dp:e} m, {da:e} rad"
        );
    }

    #[test]
    fn free_fall_matches_half_g_t_squared() {
        let params = RigidBodyParams::paper();
        let mut body = RigidBody::new(
            params,
            RigidState::at_rest(Vector3::new(0.0, 0.0, -100.0), 0.0),
        );
        let steps = 20_000; // 2 s
        for _ in 0..steps {
            body.step(&BodyWrench::default(), &DisturbanceWrench::default(), DT);
        }
        let t = steps as f64 * DT;
        let expected = -100.0 + 0.5 * params.gravity * t * t;
        assert!(
            (body.state().pos.z - expected).abs() < 1e-9,
            "{}",
            body.state().pos.z
        );
        assert!((body.state().vel.z - params.gravity * t).abs() < 1e-9);
    }

    #[test]
    fn hover_thrust_holds_altitude() {
        let params = RigidBodyParams::paper();
        let mut body = RigidBody::new(
            params,
            RigidState::at_rest(Vector3::new(0.0, 0.0, -1.0), 1.0),
        );
        let hover = BodyWrench {
            thrust: params.mass * params.gravity,
            torque: Vector3::zeros(),
        };
        for _ in 0..100_000 {
            body.step(&hover, &DisturbanceWrench::default(), DT);
        }
        assert!((body.state().pos - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
        assert!((body.state().euler().psi - 1.0).abs() < 1e-12);
    }

    #[test]
    fn constant_delta_z_with_hover_thrust_accelerates_up_at_delta() {
        // Eq. (4): z̈ = ũ − δz; at hover ũ = 0, so δz = 0.5 m/s² gives z̈ = −0.5 m/s².
        let params = RigidBodyParams::paper();
        let mut body = RigidBody::new(
            params,
            RigidState::at_rest(Vector3::new(0.0, 0.0, -1.0), 0.0),
        );
        let hover = BodyWrench {
            thrust: params.mass * params.gravity,
            torque: Vector3::zeros(),
        };
        let dist = DisturbanceWrench {
            force: Vector3::new(0.0, 0.0, params.mass * 0.5),
            torque: Vector3::zeros(),
        };
        for _ in 0..10_000 {
            body.step(&hover, &dist, DT);
        }
        assert!(
            (body.state().vel.z - (-0.5)).abs() < 1e-9,
            "{}",
            body.state().vel.z
        );
        assert!((body.state().pos.z - (-1.0 - 0.25)).abs() < 1e-9);
    }

    #[test]
    fn rests_on_floor_until_thrust_exceeds_weight_then_lifts() {
        let params = RigidBodyParams::paper();
        let mut body = RigidBody::new(
            params,
            RigidState::at_rest(Vector3::new(1.0, 2.0, 0.0), 0.5),
        );
        assert!(body.on_floor());
        let weak = BodyWrench {
            thrust: 0.9 * params.mass * params.gravity,
            // A torque and a sideways push must not make it slide or tip on the floor.
            torque: Vector3::new(0.01, 0.0, 0.01),
        };
        let push = DisturbanceWrench {
            force: Vector3::new(0.3, 0.0, 0.0),
            torque: Vector3::zeros(),
        };
        for _ in 0..1000 {
            body.step(&weak, &push, DT);
        }
        assert!(body.on_floor());
        assert_eq!(body.state().pos, Vector3::new(1.0, 2.0, 0.0));
        let strong = BodyWrench {
            thrust: 1.2 * params.mass * params.gravity,
            torque: Vector3::zeros(),
        };
        for _ in 0..1000 {
            body.step(&strong, &DisturbanceWrench::default(), DT);
        }
        assert!(!body.on_floor());
        assert!(body.state().pos.z < -1e-3);
    }

    #[test]
    fn falling_onto_floor_stops_without_penetration() {
        let params = RigidBodyParams::paper();
        let mut s = RigidState::at_rest(Vector3::new(0.0, 0.0, -0.2), 0.0);
        s.omega = Vector3::new(0.5, -0.3, 0.2);
        let mut body = RigidBody::new(params, s);
        for _ in 0..10_000 {
            body.step(&BodyWrench::default(), &DisturbanceWrench::default(), DT);
            assert!(body.state().pos.z <= 0.0);
        }
        assert!(body.on_floor());
        assert_eq!(body.state().vel, Vector3::zeros());
        assert_eq!(body.state().omega, Vector3::zeros());
        assert!(body.state().cos_tilt() > 1.0 - 1e-12);
    }

    #[test]
    fn euler_extraction_matches_paper_rotation_matrix() {
        let (phi, theta, psi) = (0.3, -0.4, 2.0);
        let q = UnitQuaternion::from_euler_angles(phi, theta, psi);
        let s = RigidState {
            pos: Vector3::zeros(),
            vel: Vector3::zeros(),
            q: *q.quaternion(),
            omega: Vector3::zeros(),
        };
        let e = s.euler();
        assert!(
            (e.phi - phi).abs() < 1e-12
                && (e.theta - theta).abs() < 1e-12
                && (e.psi - psi).abs() < 1e-12
        );
        // Paper's R, element (3,2) = SφCθ and (1,1) = CθCψ.
        let r = q.to_rotation_matrix();
        assert!((r[(2, 1)] - phi.sin() * theta.cos()).abs() < 1e-12);
        assert!((r[(0, 0)] - theta.cos() * psi.cos()).abs() < 1e-12);
    }

    #[test]
    fn euler_rates_invert_w() {
        let (phi, theta) = (0.4, -0.7);
        let eta_dot = Vector3::new(0.3, -1.2, 2.5);
        let omega = w_times(phi, theta, &eta_dot);
        assert!((euler_rates(phi, theta, &omega) - eta_dot).norm() < 1e-12);
    }

    #[test]
    fn w_with_the_euler_trigonometry_is_w_bit_for_bit() {
        let eta_dot = Vector3::new(0.3, -1.2, 2.5);
        // Inside the clamp the stored sines serve; at θ = 1.56 rad (clamped there) W recomputes.
        for (phi, theta, psi) in [(0.4, -0.7, 1.0), (-2.9, 1.2, -0.3), (0.1, 1.56, 0.0)] {
            let q = UnitQuaternion::from_euler_angles(phi, theta, psi);
            let s = RigidState {
                q: *q.quaternion(),
                ..RigidState::at_rest(Vector3::zeros(), 0.0)
            };
            let (e, trig) = s.euler_and_trig();
            assert_eq!(e, s.euler());
            assert_eq!(
                w_times_with(&trig, &eta_dot).map(f64::to_bits),
                w_times(e.phi, e.theta, &eta_dot).map(f64::to_bits)
            );
        }
    }

    #[test]
    fn euler_rates_match_finite_difference_of_integrated_attitude() {
        let mut s = RigidState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.2);
        s.omega = Vector3::new(0.7, -0.4, 1.1);
        let mut body = RigidBody::new(no_gravity(), s).without_floor();
        let before = body.state().euler();
        body.step(&BodyWrench::default(), &DisturbanceWrench::default(), DT);
        let mid = body.state().euler();
        body.step(&BodyWrench::default(), &DisturbanceWrench::default(), DT);
        let after = body.state().euler();
        let fd = |a: f64, b: f64| (b - a) / (2.0 * DT);
        assert!((fd(before.phi, after.phi) - mid.phi_rate).abs() < 1e-6);
        assert!((fd(before.theta, after.theta) - mid.theta_rate).abs() < 1e-6);
        assert!((fd(before.psi, after.psi) - mid.psi_rate).abs() < 1e-6);
    }

    #[test]
    fn paper_params_match_the_onboard_vehicle() {
        assert_eq!(
            RigidBodyParams::from_vehicle(&VehicleParams::paper()),
            RigidBodyParams::paper()
        );
    }

    #[test]
    fn airframe_round_trips_the_onboard_mixer_and_pwm_map() {
        let v = VehicleParams::paper();
        let frame = VehicleAirframe::new(&v);
        let mixer = Mixer::new(&v);
        let torque = Vector3::new(0.01, -0.02, 0.005);
        let mixed = mixer.mix(6.5, torque);
        let duties = mixed.rotor_n.map(|f| v.pwm.thrust_to_duty(f).0);
        let w = frame.unmix(&duties.map(|d| frame.duty_to_thrust(d)));
        assert!(
            (w.thrust - 6.5).abs() < 1e-9 && (w.torque - torque).norm() < 1e-9,
            "{w:?}"
        );
        // Hover of the paper vehicle sits at 50 % duty.
        assert!((4.0 * frame.duty_to_thrust(0.5) - v.mass_kg * v.gravity).abs() < 1e-9);
        assert_eq!(frame.duty_to_thrust(1.7), frame.duty_to_thrust(1.0));
    }

    #[test]
    fn motor_lag_is_exact_first_order_and_zero_lag_passes_through() {
        let mut lag = MotorLag::new(0.02, DT);
        let cmd = [1.0, 2.0, 3.0, 4.0];
        let mut stages = [[0.0; 4]; 3];
        for _ in 0..200 {
            stages = lag.step(&cmd); // 20 ms = one time constant
        }
        // The last step's start, middle and end: 19.9, 19.95 and 20 ms into the lag.
        for (stage, t) in stages.iter().zip([0.0199, 0.01995, 0.02]) {
            let expect = 1.0 - (-t / 0.02f64).exp();
            for (f, c) in stage.iter().zip(cmd) {
                assert!((f / c - expect).abs() < 1e-12, "{t}: {f} of {c}");
            }
        }
        assert_eq!(lag.thrust(), stages[2]);
        let mut none = MotorLag::new(0.0, DT);
        assert_eq!(none.step(&cmd), [cmd; 3]);
    }

    #[test]
    fn linear_drag_gives_the_exponential_approach_to_wind_and_terminal_velocity() {
        let params = RigidBodyParams::paper();
        let c = 0.3;
        let mut body = RigidBody::new(
            params,
            RigidState::at_rest(Vector3::new(0.0, 0.0, -50.0), 0.0),
        )
        .without_floor();
        body.set_drag(Vector3::new(c, c, c), Vector3::new(2.0, 0.0, 0.0));
        let idle = BodyWrench::default();
        for _ in 0..10_000 {
            body.step(&idle, &DisturbanceWrench::default(), 1e-4);
        }
        let decay = 1.0 - (-c / params.mass * 1.0).exp();
        let v = body.state().vel;
        assert!((v.x - 2.0 * decay).abs() < 1e-9, "vx {}", v.x);
        assert!(
            (v.z - params.mass * params.gravity / c * decay).abs() < 1e-9,
            "vz {}",
            v.z
        );
        assert_eq!(v.y, 0.0);
        // No drag: the drag-free arithmetic, bit for bit.
        let mut a = RigidBody::new(
            params,
            RigidState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.0),
        )
        .without_floor();
        let mut b = a.clone();
        b.set_drag(Vector3::zeros(), Vector3::new(3.0, 0.0, 0.0));
        for _ in 0..1000 {
            a.step(&idle, &DisturbanceWrench::default(), 1e-4);
            b.step(&idle, &DisturbanceWrench::default(), 1e-4);
        }
        assert_eq!(a.state(), b.state());
    }
}
