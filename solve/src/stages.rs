//! Single-axis stage chains: composing encoder angles into a bone rotation, and fitting angles to a rotation.
//!
//! A suit joint with several rotary channels is a chain of single-axis stages with zero-length links: the bone's
//! local rotation is `R(a0, θ0) · R(a1, θ1) · R(a2, θ2)`, stage 0 outermost. Composition is what the solver does
//! per sample. Fitting is the inverse, used by the synthesizer (to drive a virtual suit from motion) and by the
//! evaluator (the best any solver could do with these stages: the floor).

use crate::skeleton::{angle_between, rotation_angle, wrap_pi};
use glam::{Quat, Vec3};

/// Most stages one bone may have.
pub const MAX_STAGES: usize = 6;

/// `R(a0, θ0) · R(a1, θ1) · …` with unit axes.
pub fn compose(axes: &[Vec3], angles: &[f32]) -> Quat {
    let mut q = Quat::IDENTITY;
    for (a, t) in axes.iter().zip(angles) {
        q *= Quat::from_axis_angle(*a, *t);
    }
    q.normalize()
}

/// Rotation about unit axis `n` (in (-π, π]) that best takes `u` onto `w` (both projected onto the plane of `n`).
fn angle_about(n: Vec3, u: Vec3, w: Vec3) -> f32 {
    let up = u - n * n.dot(u);
    let wp = w - n * n.dot(w);
    n.dot(up.cross(wp)).atan2(up.dot(wp))
}

/// The solutions θ of `n1 · R(n2, θ) v = c`, nearest first to `prefer`. Returns the count (0 when out of reach:
/// then `out[0]` is the closest reachable angle).
fn solve_middle(n1: Vec3, n2: Vec3, v: Vec3, c: f32, out: &mut [f32; 2]) -> usize {
    // Rodrigues: R(n2,θ)v = v cosθ + (n2×v) sinθ + n2 (n2·v)(1−cosθ).
    let d = n1.dot(n2) * n2.dot(v);
    let a = n1.dot(v) - d;
    let b = n1.dot(n2.cross(v));
    let r = (a * a + b * b).sqrt();
    let phase = b.atan2(a);
    if r < 1e-9 {
        out[0] = 0.0;
        return 0;
    }
    let x = (c - d) / r;
    if x.abs() > 1.0 {
        out[0] = wrap_pi(phase + if x > 0.0 { 0.0 } else { std::f32::consts::PI });
        return 0;
    }
    let delta = x.acos();
    out[0] = wrap_pi(phase + delta);
    out[1] = wrap_pi(phase - delta);
    2
}

/// Distance between two angle vectors (wrapped).
fn angle_distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| wrap_pi(x - y).abs()).sum()
}

/// Fits stage angles to a target local rotation.
///
/// * three stages: exact (the two solution branches; the one nearest `prev` wins, so angles stay continuous);
/// * fewer stages: the bone's direction (`dir`, its rest head-to-tail direction) is matched first, as well as the
///   stages allow, then the remaining freedom minimises the rotation error;
/// * more than three: Gauss–Newton from `prev`.
///
/// `out` receives one angle per axis.
pub fn fit(axes: &[Vec3], dir: Vec3, target: Quat, prev: &[f32], out: &mut [f32]) {
    let target = target.normalize();
    match axes.len() {
        0 => {}
        1 => {
            let n = axes[0];
            let t = target * dir;
            let par = n.dot(dir).abs() > 0.999;
            out[0] = if par {
                crate::skeleton::twist_angle(target, n)
            } else {
                angle_about(n, dir, t)
            };
        }
        2 => fit2(axes[0], axes[1], dir, target, prev, out),
        3 => fit3(axes, target, prev, out),
        _ => {
            out.copy_from_slice(prev);
            gauss_newton(axes, target, out);
        }
    }
}

fn fit2(n1: Vec3, n2: Vec3, dir: Vec3, target: Quat, prev: &[f32], out: &mut [f32]) {
    let t = target * dir;
    let mut best = [0.0f32; 2];
    let mut best_cost = f32::INFINITY;
    let mut consider = |a: [f32; 2]| {
        let q = compose(&[n1, n2], &a);
        // Direction first (weight 100), then the whole rotation, then continuity.
        let cost = 100.0 * angle_between(q * dir, t)
            + rotation_angle(q, target)
            + 1e-3 * angle_distance(&a, prev);
        if cost < best_cost {
            best_cost = cost;
            best = a;
        }
    };
    if n2.dot(dir).abs() > 0.999 {
        // The second stage twists about the bone: stage 0 sets the direction, stage 1 the twist.
        let t0 = angle_about(n1, dir, t);
        for t0 in [t0, wrap_pi(t0 + std::f32::consts::PI)] {
            let rest = Quat::from_axis_angle(n1, -t0) * target;
            consider([t0, crate::skeleton::twist_angle(rest, n2)]);
        }
    } else {
        let mut sols = [0.0f32; 2];
        let c = n1.dot(t);
        let k = solve_middle(n1, n2, dir, c, &mut sols);
        for &t1 in sols.iter().take(k.max(1)) {
            let v = Quat::from_axis_angle(n2, t1) * dir;
            consider([angle_about(n1, v, t), t1]);
        }
        // Also the twist-optimal pair, for targets that the direction cannot pin down well.
        let t1 = crate::skeleton::twist_angle(target, n2);
        let t0 = crate::skeleton::twist_angle(target * Quat::from_axis_angle(n2, -t1), n1);
        consider([t0, t1]);
    }
    out[..2].copy_from_slice(&best);
}

fn fit3(axes: &[Vec3], target: Quat, prev: &[f32], out: &mut [f32]) {
    let (n1, n2, n3) = (axes[0], axes[1], axes[2]);
    // n1 · R(n2, θ2) n3 = n1 · L n3, since R(n1) keeps n1 and R(n3) keeps n3.
    let ln3 = target * n3;
    let mut sols = [0.0f32; 2];
    let k = solve_middle(n1, n2, n3, n1.dot(ln3), &mut sols);
    let mut best = [0.0f32; 3];
    let mut best_cost = f32::INFINITY;
    for &t2 in sols.iter().take(k.max(1)) {
        let u = Quat::from_axis_angle(n2, t2) * n3;
        let t1 = angle_about(n1, u, ln3);
        let m =
            (Quat::from_axis_angle(n1, t1) * Quat::from_axis_angle(n2, t2)).conjugate() * target;
        let t3 = crate::skeleton::twist_angle(m, n3);
        let a = [t1, t2, t3];
        let err = rotation_angle(compose(axes, &a), target);
        let cost = err * 100.0 + angle_distance(&a, prev) * 1e-3;
        if cost < best_cost {
            best_cost = cost;
            best = a;
        }
    }
    // Near the singular pose the closed form loses precision; polish with a few Gauss–Newton steps.
    gauss_newton(axes, target, &mut best);
    out[..3].copy_from_slice(&best);
}

/// Least-squares refinement of `angles` so that `compose(axes, angles)` approaches `target`.
fn gauss_newton(axes: &[Vec3], target: Quat, angles: &mut [f32]) {
    let n = axes.len().min(MAX_STAGES);
    for _ in 0..8 {
        let q = compose(&axes[..n], &angles[..n]);
        // Error as a rotation vector in the world (left) frame: target = exp(e) · q.
        let d = (target * q.conjugate()).normalize();
        let d = if d.w < 0.0 { -d } else { d };
        let e = Vec3::new(d.x, d.y, d.z) * 2.0;
        if e.length() < 1e-7 {
            return;
        }
        // Jacobian columns: world-frame axis of each stage.
        let mut cols = [Vec3::ZERO; MAX_STAGES];
        let mut acc = Quat::IDENTITY;
        for i in 0..n {
            cols[i] = acc * axes[i];
            acc *= Quat::from_axis_angle(axes[i], angles[i]);
        }
        // Damped normal equations (JᵀJ + λI) δ = Jᵀe, solved by Gaussian elimination.
        let mut m = [[0.0f64; MAX_STAGES + 1]; MAX_STAGES];
        for i in 0..n {
            for j in 0..n {
                m[i][j] = cols[i].dot(cols[j]) as f64 + if i == j { 1e-6 } else { 0.0 };
            }
            m[i][n] = cols[i].dot(e) as f64;
        }
        if !solve_linear(&mut m, n) {
            return;
        }
        for i in 0..n {
            angles[i] = wrap_pi(angles[i] + m[i][n] as f32);
        }
    }
}

/// Solves an n×n augmented system in place (partial pivoting). The solution ends up in column n.
fn solve_linear(m: &mut [[f64; MAX_STAGES + 1]; MAX_STAGES], n: usize) -> bool {
    for c in 0..n {
        let p = (c..n)
            .max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs()))
            .unwrap_or(c);
        if m[p][c].abs() < 1e-12 {
            return false;
        }
        m.swap(c, p);
        let pivot = m[c];
        for (r, row) in m.iter_mut().enumerate().take(n) {
            if r != c {
                let f = row[c] / pivot[c];
                for (x, pv) in row.iter_mut().zip(pivot.iter()).take(n + 1).skip(c) {
                    *x -= f * pv;
                }
            }
        }
    }
    for (r, row) in m.iter_mut().enumerate().take(n) {
        row[n] /= row[r];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layouts() -> Vec<Vec<Vec3>> {
        let v = |x: f32, y: f32, z: f32| Vec3::new(x, y, z).normalize();
        vec![
            vec![v(1., 0., 0.), v(0., 0., 1.), v(0., 1., 0.)],
            vec![v(1., 1., -1.), v(0., -1., -1.), v(1., 0., 0.)],
            vec![v(-1., 1., -1.), v(0., 1., 1.), v(-1., 0., 0.)],
            vec![v(1., 0.2, 0.), v(0.1, 0., 1.), v(0., 1., 0.3)],
        ]
    }

    #[test]
    fn three_stages_fit_exactly() {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) as f32 / (1u64 << 31) as f32) * 2.0 - 1.0
        };
        for axes in layouts() {
            for _ in 0..500 {
                let truth = [rnd() * 1.5, rnd() * 1.2, rnd() * 1.5];
                let q = compose(&axes, &truth);
                let mut out = [0.0; 3];
                fit(&axes, Vec3::X, q, &truth, &mut out);
                let err = rotation_angle(compose(&axes, &out), q);
                assert!(
                    err < 1e-4,
                    "axes {axes:?} truth {truth:?} got {out:?} err {err}"
                );
            }
        }
    }

    #[test]
    fn hinge_fit_projects_direction() {
        let axes = [Vec3::X];
        let q = Quat::from_rotation_x(0.7) * Quat::from_rotation_z(0.1);
        let mut out = [0.0];
        fit(&axes, -Vec3::Y, q, &[0.0], &mut out);
        assert!((out[0] - 0.7).abs() < 0.02, "{out:?}");
    }

    #[test]
    fn two_stages_reach_a_direction() {
        let axes = [Vec3::Y, Vec3::Z];
        let q = compose(&axes, &[0.4, -0.3]) * Quat::from_rotation_x(0.2);
        let mut out = [0.0; 2];
        fit(&axes, Vec3::X, q, &[0.0, 0.0], &mut out);
        let got = compose(&axes, &out) * Vec3::X;
        assert!(angle_between(got, q * Vec3::X) < 1e-4);
    }
}
