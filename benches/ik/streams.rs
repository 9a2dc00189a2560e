//! The peers' random streams: `std::mt19937` and libstdc++'s `normal_distribution`, replicated bit for bit.

/// `std::mt19937`.
pub(super) struct Mt19937 {
    pub(super) s: [u32; 624],
    pub(super) i: usize,
}

impl Mt19937 {
    pub(super) fn new(seed: u32) -> Self {
        let mut s = [0u32; 624];
        s[0] = seed;
        for i in 1..624 {
            s[i] = 1812433253u32
                .wrapping_mul(s[i - 1] ^ (s[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        Mt19937 { s, i: 624 }
    }
    pub(super) fn next(&mut self) -> u32 {
        if self.i >= 624 {
            for k in 0..624 {
                let y = (self.s[k] & 0x8000_0000) | (self.s[(k + 1) % 624] & 0x7fff_ffff);
                let mut v = self.s[(k + 397) % 624] ^ (y >> 1);
                if y & 1 != 0 {
                    v ^= 0x9908_b0df;
                }
                self.s[k] = v;
            }
            self.i = 0;
        }
        let mut y = self.s[self.i];
        self.i += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }
    /// libstdc++ `generate_canonical<double, 53>`.
    pub(super) fn canonical(&mut self) -> f64 {
        let two32 = 4294967296.0f64;
        let mut sum = self.next() as f64;
        sum += self.next() as f64 * two32;
        let r = sum / (two32 * two32);
        if r >= 1.0 {
            1.0 - f64::EPSILON / 2.0
        } else {
            r
        }
    }
}

/// libstdc++ `normal_distribution<double>` (Marsaglia polar method, the second value saved).
pub(super) struct Normal {
    pub(super) saved: Option<f64>,
    pub(super) mean: f64,
    pub(super) sd: f64,
}

impl Normal {
    pub(super) fn sample(&mut self, g: &mut Mt19937) -> f64 {
        let v = match self.saved.take() {
            Some(v) => v,
            None => loop {
                let x = 2.0 * g.canonical() - 1.0;
                let y = 2.0 * g.canonical() - 1.0;
                let r2 = x * x + y * y;
                if r2 > 1.0 || r2 == 0.0 {
                    continue;
                }
                let m = (-2.0 * r2.ln() / r2).sqrt();
                self.saved = Some(x * m);
                break y * m;
            },
        };
        v * self.sd + self.mean
    }
}
