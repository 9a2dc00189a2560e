//! Damped-least-squares IK over a serial chain of revolute and prismatic joints, in f64.
//!
//! A [`Chain`] is URDF-shaped: each joint has a fixed origin (from the previous joint's frame) followed by a
//! motion about or along a unit axis in the joint frame, and the chain ends in a fixed tip frame. It is the
//! form shared by [`crate::retarget::ik::SkeletonIk`] (a ball joint becomes three revolute stages X, Y, Z) and by the
//! benchmark's robot chains. Everything is f64: the solve runs to 1e-5 on full poses, like the peers it is
//! measured against, and costs the same as f32 here because the work is scalar.
//!
//! The solver is Levenberg–Marquardt (damped least squares with an adaptive damping λ): the step is
//! `Δq = Jᵀ (J Jᵀ + λ I)⁻¹ e` with `e` the world-frame error (translation, rotation vector) and `J` the
//! geometric Jacobian; a step is accepted only when it lowers `‖e‖`, λ starts at `μ‖e₀‖²`, shrinks tenfold
//! after a success and grows tenfold after a rejection; past [`IkParams::max_damping`] the solve stops. Limits
//! are enforced in every step by an active set: a joint whose step would leave its range is placed on the
//! bound, its contribution is subtracted from the error and the others are solved again, so no iterate is
//! ever outside the limits.
//!
//! [`Chain::solve_global`] is the global solve (for a goal far from any seed, TRAC-IK's protocol): the local solve
//! from the seed, then from random joint values within the limits until one converges or an iteration budget is
//! spent, keeping the best iterate. The restarts come from a seeded generator, so a solve is deterministic.

use glam::{DAffine3, DMat3, DVec3};

/// How a chain joint moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Rotation about the axis by the joint value (radians).
    Revolute,
    /// Translation along the axis by the joint value (metres).
    Prismatic,
}

/// One joint of a [`Chain`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainJoint {
    /// Fixed transform from the previous joint's frame (or the chain's base) to this joint's frame at zero.
    pub origin: DAffine3,
    /// Unit axis in this joint's frame.
    pub axis: DVec3,
    pub motion: Motion,
    /// Bounds of the joint value; use infinities for none.
    pub lower: f64,
    pub upper: f64,
}

/// Per-joint constants of forward kinematics: `origin.rotation · R(axis, θ) = p + c cos θ + s sin θ`.
#[derive(Debug, Clone, Copy)]
struct Pre {
    p: DMat3,
    c: DMat3,
    s: DMat3,
    rot: DMat3,
    trans: DVec3,
    /// The axis in the previous frame (origin rotation applied).
    axis: DVec3,
    revolute: bool,
}

/// `ro · R(a, θ) = p + c cos θ + s sin θ` for a unit axis `a` (Rodrigues' formula with the origin rotation
/// folded in): `[p, c, s]`. Shared by [`Chain`] and [`super::JointTree`].
pub(super) fn revolute_terms(ro: DMat3, a: DVec3) -> [DMat3; 3] {
    let ra = ro * a;
    let p = DMat3::from_cols(ra * a.x, ra * a.y, ra * a.z);
    let skew = DMat3::from_cols(
        DVec3::new(0.0, a.z, -a.y),
        DVec3::new(-a.z, 0.0, a.x),
        DVec3::new(a.y, -a.x, 0.0),
    );
    [p, ro - p, ro * skew]
}

impl Pre {
    fn new(j: &ChainJoint) -> Pre {
        let a = j.axis.normalize();
        let ro = j.origin.matrix3;
        let [p, c, s] = revolute_terms(ro, a);
        Pre {
            p,
            c,
            s,
            rot: ro,
            trans: j.origin.translation,
            axis: ro * a,
            revolute: j.motion == Motion::Revolute,
        }
    }
}

/// A serial chain: base frame, joints, tip frame.
#[derive(Debug, Clone)]
pub struct Chain {
    base: DAffine3,
    joints: Vec<ChainJoint>,
    tip: DAffine3,
    pre: Vec<Pre>,
}

/// Where the chain's tip should go, in the chain's world frame (the frame its base is given in).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    pub position: DVec3,
    /// The tip frame's rotation, or `None` for a position-only goal.
    pub rotation: Option<DMat3>,
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkParams {
    /// Convergence threshold. With a rotation goal: on `‖log₆(tip⁻¹ · goal)‖` (metres and radians in one norm,
    /// Pinocchio's CLIK criterion); position only: on the distance in metres.
    pub tolerance: f64,
    /// Most forward-kinematics evaluations (each step tried counts as one iteration).
    pub max_iterations: u32,
    /// Initial damping factor μ: the first λ (added to the diagonal of `J Jᵀ`) is `μ·‖e₀‖²`, so a seed far from
    /// the goal starts with short, gradient-like steps (better basins) and a nearby one with Gauss–Newton steps.
    pub damping: f64,
    /// Floor of the adaptive λ.
    pub min_damping: f64,
    /// Above this λ the solve gives up: no step lowers the error (a local minimum, usually on limits).
    pub max_damping: f64,
}

impl Default for IkParams {
    fn default() -> Self {
        IkParams {
            tolerance: 1e-4,
            max_iterations: 200,
            damping: 0.3,
            min_damping: 1e-6,
            max_damping: 1e3,
        }
    }
}

/// The outcome of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkResult {
    /// Forward-kinematics evaluations after the initial one.
    pub iterations: u32,
    /// Final error in the units of [`IkParams::tolerance`].
    pub error: f64,
    /// `error < tolerance`.
    pub success: bool,
}

/// Settings of [`Chain::solve_global`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalParams {
    /// Each attempt's local solve (its `max_iterations` caps one attempt).
    pub local: IkParams,
    /// Most forward-kinematics evaluations over all attempts: the budget the restarts fit in.
    pub max_iterations: u32,
    /// Seed of the restarts' random joint values (the same seed, seed values and goal give the same result).
    pub seed: u64,
}

impl Default for GlobalParams {
    fn default() -> Self {
        GlobalParams {
            // Tuned on the TRAC-IK protocol (panda, 1e-5): the fewest iterations in all for full success.
            local: IkParams {
                max_iterations: 20,
                ..IkParams::default()
            },
            max_iterations: 2000,
            seed: 0x6d6f_6361_7064,
        }
    }
}

/// The outcome of a global solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalResult {
    /// The best attempt's outcome, with `iterations` counted over all attempts.
    pub result: IkResult,
    /// Attempts made (1 = the seed converged, or the budget allowed no restart).
    pub attempts: u32,
}

/// SplitMix64: the restarts' generator (small, seeded, no state beyond one word).
#[derive(Debug, Clone, Copy)]
struct SplitMix(u64);

impl SplitMix {
    /// Uniform in [0, 1).
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Scratch space of a solve, reused across calls: after the first solve on a chain no solve allocates.
#[derive(Debug, Clone, Default)]
pub struct IkWorkspace {
    /// World position and world axis of each joint at the current iterate.
    pos: Vec<DVec3>,
    axis: Vec<DVec3>,
    /// Jacobian columns (linear, angular) at the accepted iterate.
    jac: Vec<[f64; 6]>,
    trial: Vec<f64>,
    step: Vec<f64>,
    frozen: Vec<bool>,
    /// The best joint values of a global solve so far.
    best: Vec<f64>,
}

impl IkWorkspace {
    /// A workspace sized for chains of up to `dof` joints.
    pub fn with_dof(dof: usize) -> Self {
        let mut w = IkWorkspace::default();
        w.reserve(dof);
        w
    }

    fn reserve(&mut self, n: usize) {
        if self.pos.len() < n {
            self.pos.resize(n, DVec3::ZERO);
            self.axis.resize(n, DVec3::ZERO);
            self.jac.resize(n, [0.0; 6]);
            self.trial.resize(n, 0.0);
            self.step.resize(n, 0.0);
            self.frozen.resize(n, false);
            self.best.resize(n, 0.0);
        }
    }
}

/// The tip's error against a goal: world-frame translation and rotation vector (`goal = exp(ω) · tip`).
#[derive(Debug, Clone, Copy)]
struct Error6 {
    e: [f64; 6],
    /// Weighted norm used for step acceptance (m and rad together).
    norm: f64,
}

impl Chain {
    /// A chain from its base frame (in the world), joints in order from the base, and tip frame (in the last
    /// joint's frame).
    pub fn new(base: DAffine3, joints: Vec<ChainJoint>, tip: DAffine3) -> Self {
        let pre = joints.iter().map(Pre::new).collect();
        Chain {
            base,
            joints,
            tip,
            pre,
        }
    }

    /// Number of joints (degrees of freedom).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    pub fn joints(&self) -> &[ChainJoint] {
        &self.joints
    }

    pub fn base(&self) -> DAffine3 {
        self.base
    }

    pub fn tip(&self) -> DAffine3 {
        self.tip
    }

    /// Moves the base frame (for chains that hang off a moving skeleton).
    pub fn set_base(&mut self, base: DAffine3) {
        self.base = base;
    }

    /// Replaces the tip frame.
    pub fn set_tip(&mut self, tip: DAffine3) {
        self.tip = tip;
    }

    /// Replaces joint `i`'s fixed origin.
    pub fn set_origin(&mut self, i: usize, origin: DAffine3) {
        self.joints[i].origin = origin;
        self.pre[i] = Pre::new(&self.joints[i]);
    }

    /// Clamps joint values into their limits.
    pub fn clamp(&self, q: &mut [f64]) {
        for (v, j) in q.iter_mut().zip(&self.joints) {
            *v = v.clamp(j.lower, j.upper);
        }
    }

    /// The tip frame in the world for joint values `q` (`q.len() == dof()`).
    pub fn forward(&self, q: &[f64]) -> DAffine3 {
        let mut r = self.base.matrix3;
        let mut t = self.base.translation;
        for (pre, &v) in self.pre.iter().zip(q) {
            let p = t + r * pre.trans;
            if pre.revolute {
                let (s, c) = super::trig::sin_cos(v);
                r *= pre.p + pre.c * c + pre.s * s;
                t = p;
            } else {
                t = p + (r * pre.axis) * v;
                r *= pre.rot;
            }
        }
        DAffine3 {
            matrix3: r * self.tip.matrix3,
            translation: t + r * self.tip.translation,
        }
    }

    /// Forward kinematics recording every joint's world position and axis; returns the tip frame.
    fn forward_into(&self, q: &[f64], pos: &mut [DVec3], axis: &mut [DVec3]) -> DAffine3 {
        let mut r = self.base.matrix3;
        let mut t = self.base.translation;
        for (i, (pre, &v)) in self.pre.iter().zip(q).enumerate() {
            let p = t + r * pre.trans;
            let z = r * pre.axis;
            pos[i] = p;
            axis[i] = z;
            if pre.revolute {
                let (s, c) = super::trig::sin_cos(v);
                r *= pre.p + pre.c * c + pre.s * s;
                t = p;
            } else {
                t = p + z * v;
                r *= pre.rot;
            }
        }
        DAffine3 {
            matrix3: r * self.tip.matrix3,
            translation: t + r * self.tip.translation,
        }
    }

    /// Solves for joint values that bring the tip to `goal`, starting from `q` (the seed, clamped into the
    /// limits first) and leaving the best iterate in `q`. Allocates only if `ws` is smaller than this chain.
    pub fn solve(
        &self,
        goal: &Goal,
        q: &mut [f64],
        params: &IkParams,
        ws: &mut IkWorkspace,
    ) -> IkResult {
        let n = self.dof();
        assert_eq!(q.len(), n, "one value per chain joint");
        ws.reserve(n);
        self.clamp(q);
        let rows = if goal.rotation.is_some() { 6 } else { 3 };
        let IkWorkspace {
            pos,
            axis,
            jac,
            trial,
            step,
            frozen,
            ..
        } = ws;
        let (pos, axis, jac) = (&mut pos[..n], &mut axis[..n], &mut jac[..n]);
        let (trial, step, frozen) = (&mut trial[..n], &mut step[..n], &mut frozen[..n]);

        let mut tip = self.forward_into(q, pos, axis);
        let mut err = error(&tip, goal);
        jacobian(self, pos, axis, tip.translation, jac);
        let mut lambda = (params.damping * err.norm * err.norm).max(params.min_damping);
        let mut iterations = 0;
        loop {
            let metric = converged_metric(goal, &err, params.tolerance);
            if metric < params.tolerance {
                return IkResult {
                    iterations,
                    error: metric,
                    success: true,
                };
            }
            if iterations >= params.max_iterations || lambda > params.max_damping {
                return IkResult {
                    iterations,
                    error: metric,
                    success: false,
                };
            }
            self.step(q, jac, &err, rows, lambda, step, frozen);
            for i in 0..n {
                let j = &self.joints[i];
                trial[i] = (q[i] + step[i]).clamp(j.lower, j.upper);
            }
            let t_tip = self.forward_into(trial, pos, axis);
            let t_err = error(&t_tip, goal);
            iterations += 1;
            if t_err.norm < err.norm {
                q.copy_from_slice(trial);
                tip = t_tip;
                err = t_err;
                jacobian(self, pos, axis, tip.translation, jac);
                lambda = (lambda * 0.1).max(params.min_damping);
            } else {
                // `pos` and `axis` now describe the rejected trial; the Jacobian still belongs to `q`.
                lambda *= 10.0;
            }
        }
    }

    /// A global solve (see the module docs): [`Chain::solve`] from `q`, then from random joint values within the
    /// limits (uniform; ±π, or ±1 m, where a joint has no bound) until an attempt converges or
    /// `params.max_iterations` are spent; `q` receives the best iterate (lowest error). Allocates only if `ws` is
    /// smaller than this chain.
    pub fn solve_global(
        &self,
        goal: &Goal,
        q: &mut [f64],
        params: &GlobalParams,
        ws: &mut IkWorkspace,
    ) -> GlobalResult {
        let n = self.dof();
        ws.reserve(n);
        let mut rng = SplitMix(params.seed);
        let mut local = params.local;
        let mut best = self.solve(goal, q, &local, ws);
        let mut total = best.iterations + 1;
        let mut attempts = 1;
        ws.best[..n].copy_from_slice(q);
        while !best.success && total < params.max_iterations {
            for (v, j) in q.iter_mut().zip(&self.joints) {
                let span = if j.motion == Motion::Revolute {
                    std::f64::consts::PI
                } else {
                    1.0
                };
                let lo = j.lower.max(-span);
                let hi = j.upper.min(span).max(lo);
                *v = lo + (hi - lo) * rng.next_f64();
            }
            local.max_iterations = params
                .local
                .max_iterations
                .min(params.max_iterations - total);
            let r = self.solve(goal, q, &local, ws);
            total += r.iterations + 1;
            attempts += 1;
            if r.success || r.error < best.error {
                best = r;
                ws.best[..n].copy_from_slice(q);
            }
        }
        q.copy_from_slice(&ws.best[..n]);
        best.iterations = total;
        GlobalResult {
            result: best,
            attempts,
        }
    }

    /// One damped least-squares step with the limits as an active set (`step` receives Δq).
    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        q: &[f64],
        jac: &[[f64; 6]],
        err: &Error6,
        rows: usize,
        lambda: f64,
        step: &mut [f64],
        frozen: &mut [bool],
    ) {
        let n = q.len();
        frozen.fill(false);
        let mut e = err.e;
        for _pass in 0..4 {
            // A = Σ_free J_i J_iᵀ + λ I, solve A y = e (Cholesky), Δq_i = J_iᵀ y.
            let mut a = [[0.0f64; 6]; 6];
            for (col, _) in jac.iter().zip(frozen.iter()).filter(|(_, f)| !**f) {
                for r in 0..rows {
                    let cr = col[r];
                    for (c, x) in a[r].iter_mut().enumerate().take(r + 1) {
                        *x += cr * col[c];
                    }
                }
            }
            for (r, row) in a.iter_mut().enumerate().take(rows) {
                row[r] += lambda;
            }
            let mut y = e;
            cholesky_solve(&mut a, &mut y, rows);
            for i in 0..n {
                if !frozen[i] {
                    step[i] = (0..rows).map(|r| jac[i][r] * y[r]).sum();
                }
            }
            // Joints that would leave their range go onto the bound and out of the solve.
            let mut changed = false;
            for i in 0..n {
                if frozen[i] {
                    continue;
                }
                let j = &self.joints[i];
                let to = q[i] + step[i];
                let bound = if to < j.lower {
                    j.lower
                } else if to > j.upper {
                    j.upper
                } else {
                    continue;
                };
                frozen[i] = true;
                changed = true;
                step[i] = bound - q[i];
                for (er, jr) in e.iter_mut().zip(jac[i].iter()).take(rows) {
                    *er -= jr * step[i];
                }
            }
            if !changed {
                return;
            }
        }
    }
}

/// Jacobian columns of the tip position and orientation, world frame.
fn jacobian(chain: &Chain, pos: &[DVec3], axis: &[DVec3], tip: DVec3, jac: &mut [[f64; 6]]) {
    for i in 0..pos.len() {
        let z = axis[i];
        jac[i] = if chain.pre[i].revolute {
            let l = z.cross(tip - pos[i]);
            [l.x, l.y, l.z, z.x, z.y, z.z]
        } else {
            [z.x, z.y, z.z, 0.0, 0.0, 0.0]
        };
    }
}

fn error(tip: &DAffine3, goal: &Goal) -> Error6 {
    let d = goal.position - tip.translation;
    let w = match goal.rotation {
        Some(r) => rotation_vector(&(r * tip.matrix3.transpose())),
        None => DVec3::ZERO,
    };
    let e = [d.x, d.y, d.z, w.x, w.y, w.z];
    Error6 {
        e,
        norm: (d.length_squared() + w.length_squared()).sqrt(),
    }
}

/// The convergence measure: the distance (position goals) or `‖log₆(tip⁻¹ · goal)‖`. The latter is never
/// smaller than the world error norm, so it is computed exactly only once that norm is under the tolerance.
fn converged_metric(goal: &Goal, err: &Error6, tol: f64) -> f64 {
    if goal.rotation.is_none() || err.norm >= tol {
        return err.norm;
    }
    let d = DVec3::new(err.e[0], err.e[1], err.e[2]);
    let w = DVec3::new(err.e[3], err.e[4], err.e[5]);
    log6_norm(d, w)
}

/// `‖log₆‖` of the relative transform whose rotation vector is `w` and translation `d` (both in one frame).
pub(crate) fn log6_norm(d: DVec3, w: DVec3) -> f64 {
    // log₆ linear part v = V(ω)⁻¹ d, V⁻¹ = I − ½[ω]× + (1 − (θ/2)·cot(θ/2))/θ² [ω]×².
    let t2 = w.length_squared();
    let t = t2.sqrt();
    let k = if t < 1e-4 {
        1.0 / 12.0 + t2 / 720.0
    } else {
        let h = 0.5 * t;
        (1.0 - h * h.cos() / h.sin()) / t2
    };
    let wd = w.cross(d);
    let v = d - 0.5 * wd + k * w.cross(wd);
    (v.length_squared() + t2).sqrt()
}

/// The rotation vector (axis × angle, angle in [0, π]) of a rotation matrix.
pub fn rotation_vector(m: &DMat3) -> DVec3 {
    let q = glam::DQuat::from_mat3(m).normalize();
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-12 {
        return 2.0 * v;
    }
    v * (2.0 * s.atan2(q.w) / s)
}

/// Solves `A x = b` in place for the symmetric positive definite leading `n × n` block of `a` (lower
/// triangle used); `b` receives x.
fn cholesky_solve(a: &mut [[f64; 6]; 6], b: &mut [f64; 6], n: usize) {
    for j in 0..n {
        let rj = a[j];
        let d = (rj[j] - rj[..j].iter().map(|x| x * x).sum::<f64>())
            .max(1e-300)
            .sqrt();
        a[j][j] = d;
        for row in a.iter_mut().take(n).skip(j + 1) {
            let s = row[j]
                - row[..j]
                    .iter()
                    .zip(&rj[..j])
                    .map(|(x, y)| x * y)
                    .sum::<f64>();
            row[j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i][k] * b[k];
        }
        b[i] = s / a[i][i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k][i] * b[k];
        }
        b[i] = s / a[i][i];
    }
}
