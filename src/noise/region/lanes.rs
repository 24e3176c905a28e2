//! The replicates of one pixel's quantities side by side (`Lanes`), the loop the region
//! statistics spend their time in, and its AVX2 twin.

use super::*;

/// The sums `quantities_fixed` reads, in this order: S, Cm, L^2, B, F (of the estimator),
/// S and S^2 since the counts changed.
pub(super) const LANE_SUMS: usize = 7;

pub(super) fn lane_sums(est: Estimator) -> [usize; LANE_SUMS] {
    use super::sum as i;
    let (b, f) = match est {
        Estimator::U => (i::B_U, i::F_U),
        Estimator::Split => (i::B_SPLIT, i::F_SPLIT),
    };
    [i::S, i::CM, i::L2, b, f, i::S_MEAS, i::S2_MEAS]
}

/// One pixel as [`Lanes::add`] reads it: its view, its total sums, the sums the quantities
/// read (`lane_sums`), the used blocks, the coefficients at its NB, the quantities kept.
#[derive(Clone, Copy)]
pub(super) struct LaneInput<'p, 'a>(
    pub(super) Pixel<'a>,
    pub(super) &'p Sums,
    pub(super) &'p [usize; LANE_SUMS],
    pub(super) &'p [usize],
    pub(super) &'p Coefs,
    pub(super) &'p [bool; Q],
);

/// `quantities_fixed` for every replicate of a pixel with the shared counts, one lane per
/// replicate: each lane's constants (the replicate's reciprocal counts, its weight's floor,
/// which of its quantities exist) are laid out side by side, and the loop over the replicates
/// is straight-line arithmetic, free of per-replicate `Option`s. Its arithmetic is
/// `quantities_fixed`'s, operation for operation (tested bit for bit).
pub(super) struct Lanes {
    reps: usize,
    /// The replicates as runs: replicates r0..r0 + len delete blocks g and h0..h0 + len, as
    /// indices into a pixel's table of the used blocks' sums, offset by one (0 is a column
    /// of zeros: subtracting it changes nothing).
    runs: Vec<Run>,
    inv_all: Vec<f64>,
    inv_meas: Vec<f64>,
    inv_meas1: Vec<f64>,
    inv_l2: Vec<f64>,
    inv_est: Vec<f64>,
    inv_b: Vec<f64>,
    inv_f: Vec<f64>,
    /// (REL_FLOOR lbar)^2 of the replicate (`rel_weight`).
    floor2: Vec<f64>,
    /// Whether the replicate has L^2, the measured variance, B and F, as masks (all bits
    /// set where it has; `set` reads one as a bool).
    masks: [Vec<f64>; 4],
}

/// Room past a replicate sums' column and a pixel's table of block sums for the last
/// four-wide step of a run (`Lanes::add_any`).
const RUN_PAD: usize = 3;

/// Replicates r0..r0 + len of `Lanes`: the total less block g, less block h0 + k for
/// replicate r0 + k (contiguous columns of the pixel's table: one vector loop).
#[derive(Clone, Copy, Debug)]
pub(super) struct Run {
    pub(super) r0: usize,
    pub(super) g: usize,
    pub(super) h0: usize,
    pub(super) len: usize,
}

/// The runs of the deletions `del` (slots, 0 for none), in order: consecutive replicates with
/// the same first slot and consecutive second slots. A single deletion [g, 0] is taken as
/// [0, g] (the total less 0, then less block g: the same value as less block g, then less 0,
/// bit for bit), so that none and the singles are one run, and each first block's pairs one.
pub(super) fn runs(del: &[[usize; 2]]) -> Vec<Run> {
    let mut runs: Vec<Run> = Vec::new();
    for (r, &[a, b]) in del.iter().enumerate() {
        let (g, h) = if b == 0 { (0, a) } else { (a, b) };
        match runs.last_mut() {
            Some(run) if run.g == g && run.h0 + run.len == h => run.len += 1,
            _ => runs.push(Run {
                r0: r,
                g,
                h0: h,
                len: 1,
            }),
        }
    }
    runs
}

impl Lanes {
    pub(super) fn new(
        dels: &[Deletion],
        groups: &[usize],
        reps: &[RepCounts],
        lbar: &[f64],
    ) -> Lanes {
        use super::count as k;
        let slot = |g: Option<usize>| {
            g.map_or(0, |g| {
                1 + groups.iter().position(|&u| u == g).expect("a used block")
            })
        };
        let col = |f: &dyn Fn(&RepCounts) -> f64| reps.iter().map(f).collect::<Vec<f64>>();
        Lanes {
            reps: dels.len(),
            runs: runs(
                &dels
                    .iter()
                    .map(|d| [slot(d[0]), slot(d[1])])
                    .collect::<Vec<_>>(),
            ),
            inv_all: col(&|c| c.inv[k::ALL]),
            inv_meas: col(&|c| c.inv[k::MEAS]),
            inv_meas1: col(&|c| c.inv_meas1),
            inv_l2: col(&|c| c.inv[k::L2]),
            inv_est: col(&|c| c.inv[k::EST]),
            inv_b: col(&|c| c.inv[k::B]),
            inv_f: col(&|c| c.inv[k::F]),
            floor2: lbar.iter().map(|&l| (REL_FLOOR * l).powi(2)).collect(),
            masks: [
                col(&|c| mask(c.n[k::L2] > 0.0)),
                col(&|c| mask(c.n[k::MEAS] >= 2.0)),
                col(&|c| mask(c.n[k::B] > 0.0)),
                col(&|c| mask(c.n[k::F] > 0.0)),
            ],
        }
    }

    /// Scratch for `add`: every element is written before it is read.
    pub(super) fn scratch(&self) -> Vec<f64> {
        vec![0.0; LANE_SUMS * (self.reps + RUN_PAD) + Q * self.reps]
    }

    /// Add the quantities of the pixel `p` in every replicate to `acc` (quantity k of
    /// replicate r at `acc[k * reps + r]`), for the quantities it keeps.
    ///
    /// Where the processor has AVX2 (`arch::avx2`), the replicates go four to an instruction
    /// through `avx2::quantities`: the same operations in the same order (no fused
    /// multiply-add), so the results are the same bit for bit (both paths tested against
    /// `quantities_fixed`).
    #[inline(always)]
    pub(super) fn add(&self, p: &LaneInput<'_, '_>, acc: &mut [f64], scratch: &mut [f64]) {
        #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
        if crate::arch::avx2() {
            // SAFETY: the processor has AVX2, checked just above.
            return unsafe { self.add_avx2(p, acc, scratch) };
        }
        // SAFETY: without AVX2 code.
        unsafe { self.add_any::<false>(p, acc, scratch) }
    }

    /// `add_any` compiled for AVX2. Safety: only on a processor that has it.
    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    #[target_feature(enable = "avx2")]
    unsafe fn add_avx2(&self, p: &LaneInput<'_, '_>, acc: &mut [f64], scratch: &mut [f64]) {
        // SAFETY: this function's own precondition, the processor has AVX2.
        unsafe { self.add_any::<true>(p, acc, scratch) }
    }

    /// What `add` computes; with `AVX2`, the replicates four at a time by
    /// `avx2::quantities`, the rest one at a time.
    ///
    /// Safety: with `AVX2` true, only on a processor that has AVX2 (`add_avx2`, after the
    /// check in `add`, is the one such caller).
    #[inline(always)]
    pub(super) unsafe fn add_any<const AVX2: bool>(
        &self,
        p: &LaneInput<'_, '_>,
        acc: &mut [f64],
        scratch: &mut [f64],
    ) {
        // Long: the replicates' loop written out operation for operation, mirrored by its AVX2
        // twin (lanes/avx2.rs) and tested equal to it bit for bit; split, the two would no
        // longer read side by side.
        let LaneInput(a, t, cols, groups, k3, valid) = *p;
        let n = self.reps;
        // The pixel's sums that the quantities read, a column per sum: the used blocks',
        // after a zero. (Copied element by element: `array::map` here was a call, its
        // result stored and read back through memory, block by block.)
        let mut bt = [[0.0; BLOCKS + 1 + RUN_PAD]; LANE_SUMS];
        for (s, &g) in groups.iter().enumerate() {
            let b = a.block(g);
            for (col, &c) in bt.iter_mut().zip(cols) {
                col[s + 1] = b.value(c);
            }
        }
        // Each replicate's sums: the total less its first deleted block, then its second,
        // four replicates at a time. A run's last four may reach up to three replicates past
        // it, into the padding of its column (`RUN_PAD`) or the next run's, which overwrites
        // them; the quantities read replicates 0..n alone.
        let np = n + RUN_PAD;
        let (x, q) = scratch.split_at_mut(LANE_SUMS * np);
        for &Run { r0, g, h0, len } in &self.runs {
            for (c, col) in bt.iter().enumerate() {
                let base = t.x[cols[c]] - col[g];
                for k in (0..len).step_by(4) {
                    let b: &[f64; 4] = col[h0 + k..][..4].try_into().expect("padded column");
                    let d: &mut [f64; 4] = (&mut x[c * np + r0 + k..][..4])
                        .try_into()
                        .expect("padded sums");
                    for (d, b) in d.iter_mut().zip(b) {
                        *d = base - b;
                    }
                }
            }
        }
        let [c0, c1, c2] = k3.c;
        let (no_camera, no_light) = (k3.no_camera, k3.no_light);
        // Columns of exactly n lanes each: the bounds checks in the loop fold away.
        let col = |k: usize| &x[k * np..][..n];
        let (xs, xcm, xl2, xb, xf, xsm, xs2m) =
            (col(0), col(1), col(2), col(3), col(4), col(5), col(6));
        let mut qs = q.chunks_exact_mut(n);
        let [q0, q1, q2, q3, q4, q5]: [&mut [f64]; Q] =
            std::array::from_fn(|_| &mut qs.next().expect("Q columns")[..n]);
        let (inv_all, inv_meas, inv_meas1) = (
            &self.inv_all[..n],
            &self.inv_meas[..n],
            &self.inv_meas1[..n],
        );
        let (inv_l2, inv_est, inv_b, inv_f) = (
            &self.inv_l2[..n],
            &self.inv_est[..n],
            &self.inv_b[..n],
            &self.inv_f[..n],
        );
        let floor2 = &self.floor2[..n];
        let [has_l2, has_var_r, has_b, has_f] = &self.masks;
        let (has_l2, has_var_r, has_b, has_f) =
            (&has_l2[..n], &has_var_r[..n], &has_b[..n], &has_f[..n]);
        #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
        let first = if AVX2 {
            let x = [xs, xcm, xl2, xb, xf, xsm, xs2m];
            let inv = [
                inv_all, inv_meas, inv_meas1, inv_l2, inv_est, inv_b, inv_f, floor2,
            ];
            let q = [&mut *q0, &mut *q1, &mut *q2, &mut *q3, &mut *q4, &mut *q5];
            // SAFETY: with `AVX2` true this function's precondition is that the processor
            // has AVX2.
            unsafe { avx2::quantities(x, inv, &self.masks, k3, q) }
        } else {
            0
        };
        #[cfg(not(all(target_arch = "x86_64", not(feature = "portable"))))]
        let first = 0;
        for r in first..n {
            let l = xs[r] * inv_all[r];
            let w = 1.0 / (l * l + floor2[r]);
            let v = ((xs2m[r] - xsm[r] * xsm[r] * inv_meas[r]) * inv_meas1[r]).max(0.0);
            let has_var = set(has_var_r[r]);
            let var = if has_var { v } else { 0.0 };
            let l2 = if set(has_l2[r]) {
                xl2[r] * inv_l2[r]
            } else {
                l * l - var * inv_all[r]
            };
            let cm = xcm[r] * inv_est[r];
            let inter = (cm - l2) * c0;
            let camera = if no_camera {
                0.0
            } else {
                c1 * (xb[r] * inv_b[r] - l2)
            };
            let light = if no_light {
                0.0
            } else {
                c2 * (xf[r] * inv_f[r] - l2)
            };
            let terms = (no_camera || set(has_b[r])) && (no_light || set(has_f[r]));
            q0[r] = l;
            q1[r] = if terms { inter * w } else { 0.0 };
            q2[r] = if terms { camera * w } else { 0.0 };
            q3[r] = if terms { light * w } else { 0.0 };
            q4[r] = if terms {
                (inter + camera + light) * w
            } else {
                0.0
            };
            q5[r] = if has_var { v * w } else { 0.0 };
        }
        let q = &scratch[LANE_SUMS * np..];
        for k in 0..Q {
            if valid[k] {
                for (s, x) in acc[k * n..(k + 1) * n]
                    .iter_mut()
                    .zip(&q[k * n..(k + 1) * n])
                {
                    *s += x;
                }
            }
        }
    }
}

/// All bits set if `b`, else none, as an f64 (a lane mask).
pub(super) fn mask(b: bool) -> f64 {
    f64::from_bits((b as u64).wrapping_neg())
}

/// Whether a lane mask of `mask` is set.
#[inline(always)]
pub(super) fn set(m: f64) -> bool {
    m.to_bits() != 0
}

/// The loop of `Lanes::add` four replicates at a time, for processors with AVX2.
#[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
mod avx2;
