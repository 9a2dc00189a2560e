//! `sin` and `cos` of one angle together, for forward kinematics: a Cody–Waite reduction by π/2 and Taylor
//! polynomials on [−π/4, π/4] (to x¹⁵ and x¹⁶: truncation below 5e-17), within 2e-16 of the correctly rounded
//! values for |x| < 1e5; other inputs (and NaN, ±∞) go to the standard library. About a third of `f64::sin_cos`'s
//! cost, which calls `sin` and `cos` separately.

/// π/2 split so that `k · PIO2_HI` is exact for |k| < 2²⁰: its leading 33 bits, then the rest.
const PIO2_HI: f64 = 1.5707963267341256;
const PIO2_LO: f64 = 6.077100506506192e-11;

/// `(sin x, cos x)`.
#[inline]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    if !in_range(x) {
        return x.sin_cos();
    }
    reduced(x)
}

/// `sin_cos` of every `x[i]` into `s[i]` and `c[i]` (slices of one length). The main loop has no branch and only
/// operations SSE2 has on pairs of f64 and u64, so the compiler runs two angles at a time; the fallbacks are
/// redone after it.
pub(crate) fn sin_cos_many(x: &[f64], s: &mut [f64], c: &mut [f64]) {
    assert!(
        x.len() == s.len() && x.len() == c.len(),
        "one output pair per angle"
    );
    for ((x, s), c) in x.iter().zip(s.iter_mut()).zip(c.iter_mut()) {
        (*s, *c) = reduced(*x);
    }
    for (i, x) in x.iter().enumerate() {
        if !in_range(*x) {
            (s[i], c[i]) = x.sin_cos();
        }
    }
}

/// Where the reduction below holds (false for NaN and ±∞).
#[inline]
fn in_range(x: f64) -> bool {
    x.abs() < 1e5
}

/// The reduction and polynomials, for `in_range(x)`; branch-free.
#[inline(always)]
fn reduced(x: f64) -> (f64, f64) {
    // k = x · 2/π rounded to the nearest integer (ties to even) by adding 1.5 · 2⁵²: the sum's low mantissa bits
    // are then k in two's complement, so the quadrant needs no float-to-integer conversion.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let t = x * std::f64::consts::FRAC_2_PI + SHIFT;
    let k = t - SHIFT;
    let q = t.to_bits();
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let r2 = r * r;
    const S: [f64; 7] = [
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
    ];
    const C: [f64; 7] = [
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
        1.0 / 20_922_789_888_000.0,
    ];
    let ps = S.iter().rev().fold(0.0, |acc, &c| acc * r2 + c);
    let pc = C.iter().rev().fold(0.0, |acc, &c| acc * r2 + c);
    let s = r + r * r2 * ps;
    let c = 1.0 - 0.5 * r2 + r2 * r2 * pc;
    // The quadrant by bit masks (random angles would mispredict branches): odd quadrants swap sin and cos,
    // quadrants 2 and 3 negate the sine, 1 and 2 the cosine.
    let odd = (q & 1).wrapping_neg();
    let (sb, cb) = (s.to_bits(), c.to_bits());
    let a = (cb & odd) | (sb & !odd);
    let b = (sb & odd) | (cb & !odd);
    let flip = |v: u64, quadrant: u64| f64::from_bits(v ^ ((quadrant & 2) << 62));
    (flip(a, q), flip(b, q.wrapping_add(1)))
}

#[cfg(test)]
mod tests {
    use super::{sin_cos, sin_cos_many};

    #[test]
    fn matches_the_standard_library() {
        // Joint angles, multiples of π/4 and π/2 (the reduction's edges), large values, and the fallbacks.
        let mut xs: Vec<f64> = (-20_000..=20_000).map(|i| i as f64 * 1e-3).collect();
        xs.extend((-400..=400).map(|k| k as f64 * std::f64::consts::FRAC_PI_4));
        xs.extend((0..2000).map(|i| -99_999.0 + i as f64 * 99.9937));
        xs.extend([0.0, -0.0, 1e-300, 5e-324, 1e5, -1e5, 1e9, 3e300]);
        xs.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY]);
        for &x in xs.iter().filter(|x| x.is_finite()) {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!(
                (s - s0).abs() <= 2e-16 && (c - c0).abs() <= 2e-16,
                "{x}: ({s}, {c}) vs ({s0}, {c0})"
            );
        }
        // The batch gives the same bits, fallbacks included.
        let (mut s, mut c) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
        sin_cos_many(&xs, &mut s, &mut c);
        for (i, x) in xs.iter().enumerate() {
            let (s1, c1) = sin_cos(*x);
            assert_eq!(
                (s[i].to_bits(), c[i].to_bits()),
                (s1.to_bits(), c1.to_bits()),
                "{x}"
            );
        }
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
        assert!(sin_cos(f64::INFINITY).0.is_nan());
    }
}
