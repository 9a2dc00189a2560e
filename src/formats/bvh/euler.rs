//! Euler angles in a BVH rotation order <-> quaternions (in f64), continuous along a sequence and through gimbal
//! lock.

use super::*;

pub(super) fn axis_quat(axis: usize, rad: f64) -> DQuat {
    match axis {
        0 => DQuat::from_rotation_x(rad),
        1 => DQuat::from_rotation_y(rad),
        _ => DQuat::from_rotation_z(rad),
    }
}

fn axis_mat(axis: usize, rad: f64) -> DMat3 {
    match axis {
        0 => DMat3::from_rotation_x(rad),
        1 => DMat3::from_rotation_y(rad),
        _ => DMat3::from_rotation_z(rad),
    }
}

pub(super) fn normalize_or_identity(q: DQuat) -> DQuat {
    let l = q.length();
    if l.is_finite() && l > 1e-12 {
        q / l
    } else {
        DQuat::IDENTITY
    }
}

/// Element at row `r`, column `c`.
fn el(m: &DMat3, r: usize, c: usize) -> f64 {
    m.col(c)[r]
}

pub(super) fn wrap180(a: f64) -> f64 {
    let mut a = a % 360.0;
    if a > 180.0 {
        a -= 360.0;
    } else if a <= -180.0 {
        a += 360.0;
    }
    a
}

/// `a` plus a multiple of 360 nearest to `target`.
pub(super) fn nearest_wrap(a: f64, target: f64) -> f64 {
    a + round((target - a) / 360.0) * 360.0
}

/// `x.round()` (half away from zero, the sign of zero kept) without the libm call for the values angles
/// give: for |x| < 2^52 the truncation through i64 and `x - t` are exact.
#[inline]
fn round(x: f64) -> f64 {
    if x.is_nan() || x.abs() >= 4_503_599_627_370_496.0 {
        return x.round();
    }
    let t = x as i64 as f64;
    let d = x - t;
    let r = if d >= 0.5 {
        t + 1.0
    } else if d <= -0.5 {
        t - 1.0
    } else {
        t
    };
    r.copysign(x)
}

/// `x.hypot(y) < 1e-6` (the middle angle at ±90°), with the sum of squares deciding where it is clear.
#[inline]
fn gimbal_locked(x: f64, y: f64) -> bool {
    let s = x * x + y * y;
    if s > 1.000_001e-12 {
        false
    } else if s < 0.999_999e-12 {
        true
    } else {
        x.hypot(y) < 1e-6
    }
}

fn order_axes(order: [Channel; 3]) -> [usize; 3] {
    let axes = order.map(|c| c.axis());
    assert!(
        order.iter().all(|c| c.is_rotation())
            && axes[0] != axes[1]
            && axes[1] != axes[2]
            && axes[0] != axes[2],
        "rotation order must be three distinct rotation channels, got {order:?}"
    );
    axes
}

/// Compose Euler angles (degrees) in `order`: `R = R_order[0] · R_order[1] · R_order[2]`.
pub fn euler_to_quat(angles_deg: [f32; 3], order: [Channel; 3]) -> Quat {
    let axes = order_axes(order);
    let mut q = DQuat::IDENTITY;
    for (a, v) in axes.iter().zip(angles_deg) {
        q *= axis_quat(*a, (v as f64).to_radians());
    }
    q.as_quat()
}

/// Decompose a quaternion into Euler angles (degrees) for `order` (three distinct rotation
/// channels), so that `euler_to_quat(result, order)` reproduces `q`. With `prev`, the solution
/// (of the two branches, plus multiples of 360°) nearest to `prev` is chosen; at gimbal lock the
/// last angle is held at its previous value (0 without `prev`). Without `prev` the middle angle is
/// in [-90, 90] and the others in (-180, 180].
pub fn quat_to_euler(q: Quat, order: [Channel; 3], prev: Option<[f32; 3]>) -> [f32; 3] {
    let [i, j, k] = order_axes(order);
    // Parity: +1 for cyclic orders (XYZ, YZX, ZXY), -1 otherwise.
    let s = if (j + 3 - i) % 3 == 1 { 1.0 } else { -1.0 };
    let m = DMat3::from_quat(normalize_or_identity(q.as_dquat()));
    let prev = prev.map(|p| p.map(|v| v as f64));

    // Row i of R = row i of Rj(b)·Rk(c) = [cb·cc, -s·cb·sc, s·sb] at columns (i, j, k).
    let rii = el(&m, i, i);
    let rij = el(&m, i, j);
    // One candidate for c in gimbal lock, else two (no allocation: this runs for every joint of every frame).
    let (candidates, n_candidates) = if gimbal_locked(rii, rij) {
        ([prev.map_or(0.0, |p| p[2]).to_radians(), 0.0], 1)
    } else {
        let c = (-s * rij).atan2(rii);
        ([c, c + std::f64::consts::PI], 2)
    };

    let solve = |c: f64| -> [f64; 3] {
        // N = R · Rk(c)^T = Ri(a) · Rj(b); only the four elements used, each computed as the whole product
        // computes it (the same operations in the same order, so the same bits).
        let rk = axis_mat(k, c);
        let n = |r: usize, col: usize| {
            el(&m, r, 0) * el(&rk, col, 0)
                + el(&m, r, 1) * el(&rk, col, 1)
                + el(&m, r, 2) * el(&rk, col, 2)
        };
        // Column j of N = Ri(a)·e_j = cos a·e_j + s·sin a·e_k.
        let a = (s * n(k, j)).atan2(n(j, j));
        // Row i of N = row i of Rj(b) = [cos b at i, s·sin b at k].
        let b = (s * n(i, k)).atan2(n(i, i));
        [a.to_degrees(), b.to_degrees(), c.to_degrees()]
    };

    // Each candidate's angles (wrapped: towards `prev`, or into the principal ranges) and its cost.
    let eval = |c: f64| -> ([f64; 3], f64) {
        let mut e = solve(c);
        let cost = match prev {
            Some(p) => {
                for n in 0..3 {
                    e[n] = nearest_wrap(e[n], p[n]);
                }
                (0..3).map(|n| (e[n] - p[n]).powi(2)).sum::<f64>()
            }
            None => {
                for v in &mut e {
                    *v = wrap180(*v);
                }
                // Prefer the branch with |b| <= 90.
                if e[1].abs() <= 90.0 + 1e-9 {
                    0.0
                } else {
                    1.0
                }
            }
        };
        (e, cost)
    };

    let first = eval(candidates[0]);
    if let (Some(p), 2) = (prev, n_candidates) {
        // The other branch, c + 180°, is (a + 180°, 180° − b, c + 180°): its cost, from the first branch's
        // angles, is within far less than `MARGIN` of what solving it gives. Where it clearly costs more, the
        // first branch is the answer without solving the other (two atan2 and a sincos fewer per joint);
        // otherwise both are solved and compared exactly, so the result is the same either way.
        const MARGIN: f64 = 1e-3;
        let e = first.0;
        let other = [e[0] + 180.0, 180.0 - e[1], e[2] + 180.0];
        // An estimate only (multiplying by 1/360 rather than dividing): the margin absorbs the difference.
        let cost = (0..3)
            .map(|n| {
                let d = other[n] - p[n];
                let d = d - round(d * (1.0 / 360.0)) * 360.0;
                d * d
            })
            .sum::<f64>();
        if cost > first.1 + MARGIN {
            return [e[0] as f32, e[1] as f32, e[2] as f32];
        }
    }
    let mut best = first;
    for &c in &candidates[1..n_candidates] {
        let (e, cost) = eval(c);
        if cost < best.1 {
            best = (e, cost);
        }
    }
    let e = best.0;
    [e[0] as f32, e[1] as f32, e[2] as f32]
}
