//! One pixel's share of an iteration block: its counts and its f32 sums (`Block`), the sums
//! alone as the image's planes keep them (`BlockSums`, the counts kept once per plane where
//! every pixel has the same), and how an iteration writes either (`BlockMut`).

use super::{count, sum, Sums};

/// One block's sums with its counts (68 bytes): u32 counts, f32 sums, f32 nested-radius
/// differences. The running total beside the blocks keeps f64 sums; a block's part of a
/// statistic is a difference of the total and the block (a jackknife replicate), which f32
/// rounding of the block (about 6e-8 sqrt(m / 3) of a block of m iterations) moves by about
/// 3e-8 m / tau of the replicates' spread, where an iteration's estimates of Cm, B, F and
/// L^2 vary by a relative tau (tested in `tests.rs`; docs/noise-model.md §6.1).
///
/// The sum whose f32 rounding would matter most is that of S^2, which the measured variance
/// takes the square of the mean from: at a relative noise of 1/1000 per iteration its f32
/// rounding would be as large as the variance itself. In its place a block keeps the sum of
/// squared deviations from its own mean (`x[sum::S2_MEAS]`, Welford's update), which has no
/// such cancellation: [`Block::value`] gives back S^2's sum.
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Zeroable)]
pub struct Block {
    pub n: [u32; 6],
    /// The sums of `Sums::x`, but at `sum::S2_MEAS` the sum of squared deviations of S from
    /// the block's mean since the counts changed.
    pub x: [f32; 9],
    /// Sums of the nested-radius differences (`Sums::d`); they only feed the bias estimate,
    /// whose noise is far above their rounding.
    pub d: [f32; 2],
}

/// A block's sums without its counts (44 bytes): how the image's planes keep them, the
/// counts held once for the plane where every pixel has the same (`Accum`).
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Zeroable)]
pub struct BlockSums {
    pub x: [f32; 9],
    pub d: [f32; 2],
}

impl BlockSums {
    /// Add one iteration's sums `d` (its S at `sum::S_MEAS`) to a block whose measured
    /// count was `meas` before it.
    #[inline(always)]
    pub(super) fn add(&mut self, d: &Sums, meas: u32) {
        // Welford: the squared deviation from the mean before and after the new S.
        let (n0, s0) = (meas as f64, self.x[sum::S_MEAS] as f64);
        let s = d.x[sum::S_MEAS];
        let before = if n0 > 0.0 { s0 / n0 } else { s };
        let after = (s0 + s) / (n0 + 1.0);
        for k in 0..9 {
            if k != sum::S2_MEAS {
                self.x[k] = (self.x[k] as f64 + d.x[k]) as f32;
            }
        }
        self.x[sum::S2_MEAS] = (self.x[sum::S2_MEAS] as f64 + (s - before) * (s - after)) as f32;
        for k in 0..2 {
            self.d[k] = (self.d[k] as f64 + d.d[k]) as f32;
        }
    }
}

/// Forget what depends on the counts in a block's sums: its part of the measured variance.
pub(super) fn restart_sums(b: &mut BlockSums) {
    b.x[sum::S_MEAS] = 0.0;
    b.x[sum::S2_MEAS] = 0.0;
}

/// Forget what depends on the counts in a block (`restart_sums`, and its measured count).
pub(super) fn restart_block(b: &mut Block) {
    b.n[count::MEAS] = 0;
    b.x[sum::S_MEAS] = 0.0;
    b.x[sum::S2_MEAS] = 0.0;
}

/// The counts an iteration adds (each 0 or 1), one bit each; ALL is always set, so a pixel
/// an iteration wrote has a nonzero kind and one it skipped a zero.
#[inline(always)]
pub(super) fn kind_of(d: &Sums) -> u8 {
    (0..6).fold(0u8, |k, i| k | (((d.n[i] != 0.0) as u8) << i))
}

/// Add the counts of an iteration of kind `k` (`kind_of`) to `n`.
#[inline(always)]
pub(super) fn add_kind(n: &mut [u32; 6], k: u8) {
    for (i, c) in n.iter_mut().enumerate() {
        *c += ((k >> i) & 1) as u32;
    }
}

impl Block {
    /// A block from its counts and sums.
    #[inline(always)]
    pub fn from_parts(n: [u32; 6], s: &BlockSums) -> Block {
        Block { n, x: s.x, d: s.d }
    }

    /// Its sums alone.
    #[inline(always)]
    pub fn sums_part(&self) -> BlockSums {
        BlockSums {
            x: self.x,
            d: self.d,
        }
    }

    /// Nothing added: every count and sum zero.
    pub fn is_empty(&self) -> bool {
        *self == Block::default()
    }

    /// Sum `k` of `Sums::x` (S^2's sum from the deviations and the mean).
    #[inline(always)]
    pub fn value(&self, k: usize) -> f64 {
        let x = self.x[k] as f64;
        if k != sum::S2_MEAS {
            return x;
        }
        let (n, s) = (self.n[count::MEAS] as f64, self.x[sum::S_MEAS] as f64);
        if n > 0.0 {
            x + s * s / n
        } else {
            x
        }
    }

    pub fn sums(&self) -> Sums {
        Sums {
            n: self.n.map(|c| c as f64),
            x: std::array::from_fn(|k| self.value(k)),
            d: self.d.map(|d| d as f64),
        }
    }

    /// Add one iteration's sums `d` (counts of 0 or 1, and its S at `sum::S_MEAS`).
    #[inline(always)]
    pub(super) fn add(&mut self, d: &Sums) {
        let mut s = self.sums_part();
        s.add(d, self.n[count::MEAS]);
        (self.x, self.d) = (s.x, s.d);
        add_kind(&mut self.n, kind_of(d));
    }

    /// Add another block of the same pixel (other iterations). The deviations combine as
    /// Chan, Golub and LeVeque's pairwise update: both sums of squared deviations, plus the
    /// squared difference of the two means times na nb / (na + nb). False where a count
    /// would overflow (and `self` unchanged).
    #[must_use]
    pub fn merge(&mut self, o: &Block) -> bool {
        let mut n = self.n;
        for k in 0..6 {
            match n[k].checked_add(o.n[k]) {
                Some(c) => n[k] = c,
                None => return false,
            }
        }
        let m2 = {
            let (na, nb) = (self.n[count::MEAS] as f64, o.n[count::MEAS] as f64);
            let (sa, sb) = (self.x[sum::S_MEAS] as f64, o.x[sum::S_MEAS] as f64);
            let (qa, qb) = (self.x[sum::S2_MEAS] as f64, o.x[sum::S2_MEAS] as f64);
            if na > 0.0 && nb > 0.0 {
                let delta = sa / na - sb / nb;
                qa + qb + delta * delta * na * nb / (na + nb)
            } else {
                qa + qb
            }
        };
        self.n = n;
        for k in 0..9 {
            self.x[k] = (self.x[k] as f64 + o.x[k] as f64) as f32;
        }
        self.x[sum::S2_MEAS] = m2 as f32;
        for k in 0..2 {
            self.d[k] = (self.d[k] as f64 + o.d[k] as f64) as f32;
        }
        true
    }
}

/// Where an iteration writes a pixel's block.
pub enum BlockMut<'a> {
    /// A block held whole (a record).
    Whole(&'a mut Block),
    /// The sums of a plane whose counts are the pixel's own.
    Own(&'a mut BlockSums, &'a mut [u32; 6]),
    /// The sums of a plane whose counts every pixel shares: `meas` is the shared measured
    /// count before this iteration, and the counts the iteration adds are left in `kind`
    /// (`kind_of`) for the plane to take up once the iteration is done (`Accum::finish`).
    Shared {
        sums: &'a mut BlockSums,
        meas: u32,
        kind: &'a mut u8,
    },
}

impl BlockMut<'_> {
    /// Add one iteration's sums `d`.
    #[inline(always)]
    pub(super) fn add(self, d: &Sums) {
        match self {
            BlockMut::Whole(b) => b.add(d),
            BlockMut::Own(s, n) => {
                s.add(d, n[count::MEAS]);
                add_kind(n, kind_of(d));
            }
            BlockMut::Shared { sums, meas, kind } => {
                sums.add(d, meas);
                *kind = kind_of(d);
            }
        }
    }
}

#[cfg(test)]
mod tests;
