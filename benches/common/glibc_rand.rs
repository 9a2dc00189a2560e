//! glibc's `rand()` replicated for the benchmarks that run the Pinocchio peer: its `randomConfiguration` draws
//! from it (`lo + (hi − lo)·rand()/RAND_MAX` per joint), so the same stream gives the same configurations.

/// glibc `rand()` (TYPE_3 additive feedback), as seeded by default (`srand(1)`).
pub(crate) struct GlibcRand {
    r: [u32; 34],
    i: usize,
}

impl GlibcRand {
    pub(crate) fn new() -> Self {
        let mut r = [0i64; 34];
        r[0] = 1;
        for i in 1..31 {
            r[i] = (16807 * r[i - 1]) % 2147483647;
            if r[i] < 0 {
                r[i] += 2147483647;
            }
        }
        for i in 31..34 {
            r[i] = r[i - 31];
        }
        let mut g = GlibcRand {
            r: r.map(|v| v as u32),
            i: 0,
        };
        for _ in 34..344 {
            g.step();
        }
        g
    }
    /// Next element of `r[i] = r[i−31] + r[i−3]`, kept in a 34-slot ring.
    fn step(&mut self) -> u32 {
        let n = self.r.len();
        let v = self.r[(self.i + n - 31 + 34) % n].wrapping_add(self.r[(self.i + n - 3 + 34) % n]);
        self.r[(self.i + 34) % n] = v;
        self.i += 1;
        v
    }
    pub(crate) fn rand(&mut self) -> i32 {
        (self.step() >> 1) as i32
    }
}

impl GlibcRand {
    /// `lo + (hi − lo)·rand()/RAND_MAX`, as Pinocchio draws a bounded joint value.
    pub(crate) fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + ((hi - lo) * self.rand() as f64) / 2147483647.0
    }
}
