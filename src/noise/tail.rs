//! How heavy is the tail of what an estimate averages (docs/noise-model.md §6).
//!
//! A mean of draws whose distribution has a Pareto-like upper tail with shape k has finite
//! variance only for k < 1/2; for 1/2 <= k < 1 it converges, but slowly and with a standard
//! error that understates the error; for k >= 1 it does not converge at all. The shape is
//! estimated as Pareto-smoothed importance sampling does (Vehtari, Simpson, Gelman, Yao,
//! Gabry, JMLR 2024): fit a generalized Pareto distribution to the M largest of S draws,
//! M = ceil(3 sqrt S) (S/5 for S <= 225), with the profile-likelihood estimator of Zhang and
//! Stephens (Technometrics 2009) and a weak prior that pulls k toward 1/2 when M is small.
//!
//! Each pixel keeps only its [`TOP`] largest draws of each series. Pooled over a region
//! (each pixel's draws scaled by what one draw weighs in the region's mean), the pooled
//! largest values are exact down to the largest TOP-th value of any pixel that dropped
//! draws; the fit uses at most those.

/// Largest draws kept per pixel and series.
pub const TOP: usize = 8;

/// Fewest draws for which a shape is reported (M >= 10 tail draws); below, "not yet
/// diagnosable".
pub const MIN_DRAWS: f64 = 50.0;

/// Fewest draws of every pixel in a pool. Draws are scaled by the pixel's own estimates,
/// which bounds them by the pixel's draw count (S / L <= n draws): with fewer, pooled
/// tails end in a wall of ties that says nothing about the shape.
pub const MIN_PIXEL_DRAWS: f64 = 16.0;

/// The TOP largest values seen, in decreasing order. All zero bits is the empty list (the
/// accumulators of a large image come from zeroed memory, `Accum::new`).
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Zeroable)]
pub struct Top {
    /// `v[..len]` are the values; the rest is 0.
    v: [f32; TOP],
    len: u8,
}

impl Top {
    /// Offer one draw (NaN and -inf are ignored).
    #[inline]
    pub fn add(&mut self, x: f64) {
        let x = x as f32;
        let n = self.len as usize;
        if x.is_nan() || x == f32::NEG_INFINITY || (n == TOP && x <= self.v[TOP - 1]) {
            return;
        }
        // Into the free slot, or over the smallest of a full list, then up into order.
        let mut k = n.min(TOP - 1);
        while k > 0 && self.v[k - 1] < x {
            self.v[k] = self.v[k - 1];
            k -= 1;
        }
        self.v[k] = x;
        self.len = (n + 1).min(TOP) as u8;
    }

    /// The values kept, largest first.
    pub fn values(&self) -> &[f32] {
        &self.v[..self.len as usize]
    }

    /// A list holding `values` (at most TOP, largest first, none NaN); None otherwise. For
    /// reading a list back from a state file.
    pub fn from_values(values: &[f32]) -> Option<Top> {
        if values.len() > TOP
            || values.iter().any(|x| x.is_nan())
            || values.windows(2).any(|w| w[0] < w[1])
        {
            return None;
        }
        let mut t = Top::default();
        t.v[..values.len()].copy_from_slice(values);
        t.len = values.len() as u8;
        Some(t)
    }

    /// Merge another list (the larger TOP of both).
    pub fn merge(&mut self, o: &Top) {
        for &x in o.values() {
            self.add(x as f64);
        }
    }
}

/// Generalized Pareto shape k of exceedances `x` (all >= 0, sorted increasing, not all 0),
/// by Zhang and Stephens' profile-likelihood average over a grid of theta = -k / sigma,
/// with the weakly informative prior of the PSIS diagnostic (k pulled toward 1/2 with the
/// weight of 10 draws).
pub fn gpd_shape(x: &[f64]) -> f64 {
    let n = x.len();
    let nf = n as f64;
    let xmax = x[n - 1];
    // First quartile; a positive one where ties at the threshold fill the bottom.
    let q = (((nf / 4.0) + 0.5).floor() as usize).clamp(1, n) - 1;
    let xq = x[q..].iter().copied().find(|&v| v > 0.0).unwrap_or(xmax);
    let m = 30 + (nf.sqrt() as usize);
    let k_of = |theta: f64| x.iter().map(|&v| (-theta * v).ln_1p()).sum::<f64>() / nf;
    let thetas: Vec<f64> = (1..=m)
        .map(|j| 1.0 / xmax + (1.0 - (m as f64 / (j as f64 - 0.5)).sqrt()) / (3.0 * xq))
        .collect();
    let ll: Vec<f64> = thetas
        .iter()
        .map(|&t| {
            let k = k_of(t);
            if t == 0.0 || k == 0.0 {
                // The exponential limit: log-likelihood of rate 1/mean.
                let mean = x.iter().sum::<f64>() / nf;
                -nf * (mean.ln() + 1.0)
            } else {
                nf * ((-t / k).ln() - k - 1.0)
            }
        })
        .collect();
    let lmax = ll.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let wsum: f64 = ll.iter().map(|&l| (l - lmax).exp()).sum();
    let theta: f64 = thetas
        .iter()
        .zip(&ll)
        .map(|(&t, &l)| t * (l - lmax).exp() / wsum)
        .sum();
    let k = k_of(theta);
    (k * nf + 10.0 * 0.5) / (nf + 10.0)
}

/// The shape below which a mean of S draws is trusted: min(1 - 1/log10 S, 0.7).
pub fn threshold(draws: f64) -> f64 {
    (1.0 - 1.0 / draws.log10()).min(0.7)
}

/// Tail draws used for S draws.
pub fn tail_length(draws: f64) -> usize {
    if draws > 225.0 {
        (3.0 * draws.sqrt()).ceil() as usize
    } else {
        (draws / 5.0).ceil() as usize
    }
}

/// Whether a pixel with `draws` draws can join a diagnosable pool (`MIN_PIXEL_DRAWS`).
pub fn enough_draws(draws: f64) -> bool {
    draws >= MIN_PIXEL_DRAWS
}

/// One tail pooled over pixels (empty: `Pool::new`).
#[derive(Clone, Debug)]
pub struct Pool {
    /// The pooled values at or above `exact_above` (and some below it, until the next
    /// `prune`).
    values: Vec<f64>,
    /// Below this, pooled values may be missing (a pixel dropped draws under it). It only
    /// rises as pixels join, and the diagnosis reads no value below it: such values are
    /// dropped as the pool grows, which keeps a region's pool to a few values a pixel
    /// rather than every pixel's TOP of each series.
    exact_above: f64,
    /// The values' length after the last `prune`.
    pruned_at: usize,
    /// The most values the diagnosis can read (`Pool::capped`): the largest `cap` are kept.
    cap: usize,
    draws: f64,
    /// The fewest draws of any pixel added.
    fewest: f64,
}

/// A tail's diagnosis: its shape (None: not diagnosable) and the draws behind it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnosis {
    pub khat: Option<f64>,
    pub draws: f64,
}

impl Diagnosis {
    /// Trusted: diagnosed and below the sample-size threshold.
    pub fn reliable(&self) -> bool {
        self.khat.is_some_and(|k| k < threshold(self.draws))
    }
    /// The heavier of two tails (both must be diagnosable).
    pub fn heavier(self, o: Diagnosis) -> Diagnosis {
        Diagnosis {
            khat: match (self.khat, o.khat) {
                (Some(a), Some(b)) => Some(a.max(b)),
                _ => None,
            },
            draws: self.draws.min(o.draws),
        }
    }
}

impl Default for Pool {
    fn default() -> Self {
        Pool::new()
    }
}

impl Pool {
    pub fn new() -> Self {
        Pool {
            values: Vec::new(),
            exact_above: f64::NEG_INFINITY,
            pruned_at: 0,
            cap: usize::MAX,
            draws: 0.0,
            fewest: f64::INFINITY,
        }
    }

    /// An empty pool that will hold no more than `draws` draws in all: its diagnosis reads
    /// at most the largest `tail_length(draws) + 1` values (the tail length only grows with
    /// the draws, and a value once below that many larger ones stays below them), so only
    /// those are kept.
    pub fn capped(draws: f64) -> Self {
        Pool {
            cap: tail_length(draws.max(0.0)).saturating_add(1),
            ..Pool::new()
        }
    }

    /// A pixel's largest draws, out of `draws`, each multiplied by `scale` > 0.
    pub fn add(&mut self, top: &Top, draws: f64, scale: f64) {
        if scale.is_nan() || scale <= 0.0 || scale.is_infinite() || draws <= 0.0 {
            return;
        }
        self.draws += draws;
        self.fewest = self.fewest.min(draws);
        if self.undiagnosable() {
            return;
        }
        let v = top.values();
        self.values.extend(v.iter().map(|&x| x as f64 * scale));
        if draws > v.len() as f64 {
            // This pixel dropped draws below its smallest kept one (or kept none).
            let floor = v.last().map_or(f64::INFINITY, |&x| x as f64 * scale);
            self.exact_above = self.exact_above.max(floor);
        }
        self.prune();
    }

    /// Drop the values the diagnosis cannot read (not finite, or below `exact_above`) once
    /// the pool has doubled since the last time: amortized, one pass per doubling.
    fn prune(&mut self) {
        if self.values.len() >= self.pruned_at.max(1024).saturating_mul(2) {
            let floor = self.exact_above;
            self.values.retain(|x| x.is_finite() && *x >= floor);
            if self.values.len() > self.cap {
                // The largest `cap` (ties: equal values, so which of them stay changes
                // nothing).
                self.values
                    .select_nth_unstable_by(self.cap - 1, |a, b| b.total_cmp(a));
                self.values.truncate(self.cap);
            }
            self.pruned_at = self.values.len();
        }
    }

    /// Add everything another pool holds (pools of parts of a region, joined: the same
    /// diagnosis as one pool filled with all their pixels, whatever the order).
    pub fn absorb(&mut self, o: Pool) {
        self.cap = self.cap.min(o.cap);
        self.exact_above = self.exact_above.max(o.exact_above);
        self.draws += o.draws;
        self.fewest = self.fewest.min(o.fewest);
        if !self.undiagnosable() {
            self.values.extend(o.values);
            self.prune();
        }
    }

    /// True once a pixel with too few draws has joined: then nothing else can make the pool
    /// diagnosable (`diagnose`), and its values are dropped rather than kept.
    fn undiagnosable(&mut self) -> bool {
        let dead = !enough_draws(self.fewest);
        if dead {
            self.values = Vec::new();
        }
        dead
    }

    pub fn diagnose(&mut self) -> Diagnosis {
        let draws = self.draws;
        let none = Diagnosis { khat: None, draws };
        if draws < MIN_DRAWS || !enough_draws(self.fewest) {
            return none;
        }
        let v = &mut self.values;
        v.retain(|x| x.is_finite());
        // The values at or above `exact_above` (the first of them in decreasing order), and
        // of those the largest m + 1 in decreasing order: selected, then only they sorted (a
        // region's pool holds every pixel's kept draws, its tail a few thousand of them).
        let exact = v.iter().filter(|&&x| x >= self.exact_above).count();
        let m = tail_length(draws).min(exact.saturating_sub(1));
        if m < 10 {
            return none;
        }
        let desc = |a: &f64, b: &f64| b.total_cmp(a);
        // m < exact <= v.len(): the (m + 1)-th largest exists.
        v.select_nth_unstable_by(m, desc);
        v[..m].sort_unstable_by(desc);
        let u = v[m];
        let mut x: Vec<f64> = v[..m].iter().map(|&a| a - u).collect();
        x.reverse();
        if x[m - 1] <= 0.0 {
            // All tail draws equal: a flat (bounded) tail.
            return Diagnosis {
                khat: Some(-1.0),
                draws,
            };
        }
        Diagnosis {
            khat: Some(gpd_shape(&x)),
            draws,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Purpose, Rng};

    fn rng(k: u64) -> Rng {
        Rng::new(77, k, Purpose::PathTracer, 0)
    }

    /// Pareto-type draws with tail shape k: (U^-k - 1) / k (a generalized Pareto variate).
    fn gpd(r: &mut Rng, k: f64) -> f64 {
        let u = 1.0 - r.uniform() as f64;
        (u.powf(-k) - 1.0) / k
    }

    #[test]
    fn top_keeps_the_largest_in_order() {
        let mut t = Top::default();
        let mut all = Vec::new();
        let mut r = rng(0);
        for _ in 0..1000 {
            let x = r.uniform() as f64 * 100.0 - 50.0;
            t.add(x);
            all.push(x as f32);
        }
        t.add(f64::NAN);
        all.sort_by(|a, b| b.total_cmp(a));
        assert_eq!(t.values(), &all[..TOP]);
        let mut few = Top::default();
        few.add(3.0);
        few.add(-1.0);
        assert_eq!(few.values(), &[3.0, -1.0]);
        // Every length up to past full, with ties, zeros and negatives (a list's empty slots
        // are zeros, which must not pass for values), and -inf ignored.
        for n in 0..TOP + 4 {
            let mut t = Top::default();
            let mut all = Vec::new();
            for i in 0..n {
                let x = [0.0, -2.0, 1.0, 0.0, -2.0, 5.0][i % 6] - (i / 6) as f64;
                t.add(x);
                all.push(x as f32);
            }
            t.add(f64::NEG_INFINITY);
            all.sort_by(|a, b| b.total_cmp(a));
            assert_eq!(t.values(), &all[..n.min(TOP)], "{n} draws");
        }
    }

    /// The diagnosis selects its tail (the largest m + 1 values) instead of sorting the whole
    /// pool: the same shape, bit for bit, as from the fully sorted pool, with ties (values
    /// rounded to a grid), pixels that dropped draws (`exact_above`) and pools of every size.
    #[test]
    fn the_selected_tail_is_the_sorted_pools_tail() {
        let mut r = rng(5);
        let mut checked = 0;
        for (pixels, draws) in [(40usize, 8.0), (300, 40.0), (3000, 20.0), (2000, 100.0)] {
            let mut pool = Pool::new();
            for p in 0..pixels {
                let mut t = Top::default();
                for _ in 0..draws as usize {
                    // ties: a fifth of the draws on a coarse grid
                    let x = gpd(&mut r, 0.4);
                    t.add(if p % 5 == 0 {
                        (x * 4.0).round() / 4.0
                    } else {
                        x
                    });
                }
                pool.add(&t, draws, 1.0 + (p % 3) as f64);
            }
            // the reference: sort everything, as the diagnosis did before
            let mut v: Vec<f64> = pool
                .values
                .iter()
                .copied()
                .filter(|x| x.is_finite())
                .collect();
            v.sort_unstable_by(|a, b| b.total_cmp(a));
            let exact = v.iter().take_while(|&&x| x >= pool.exact_above).count();
            let m = tail_length(pool.draws).min(exact.saturating_sub(1));
            let want = (m >= 10).then(|| {
                let mut x: Vec<f64> = v[..m].iter().map(|&a| a - v[m]).collect();
                x.reverse();
                if x[m - 1] <= 0.0 {
                    -1.0
                } else {
                    gpd_shape(&x)
                }
            });
            let got = pool.diagnose().khat;
            assert_eq!(
                got.map(f64::to_bits),
                want.map(f64::to_bits),
                "{pixels} pixels"
            );
            checked += got.is_some() as usize;
        }
        assert!(checked >= 3, "{checked} pools diagnosed");
    }

    /// Shape recovered within its sampling error: the estimator's standard deviation is
    /// about (1 + k) / sqrt(M) (the maximum-likelihood rate); 3 of them, plus the prior's
    /// pull (k - 1/2) 10 / (M + 10).
    #[test]
    fn known_pareto_shapes_are_recovered() {
        for (seed, &k) in [0.2, 0.5, 0.8, 1.2].iter().enumerate() {
            let mut r = rng(10 + seed as u64);
            let s = 20_000.0;
            let mut pool = Pool::new();
            // 500 "pixels" of 40 draws each, at scales 1..10, pooled with their scale undone.
            for p in 0..500 {
                let scale = 1.0 + (p % 10) as f64;
                let mut t = Top::default();
                for _ in 0..40 {
                    let x = gpd(&mut r, k) * scale;
                    t.add(x);
                }
                pool.add(&t, 40.0, 1.0 / scale);
            }
            let d = pool.diagnose();
            let m = tail_length(s) as f64;
            let tol = 3.0 * (1.0 + k) / m.sqrt() + (k - 0.5f64).abs() * 10.0 / (m + 10.0);
            let got = d.khat.expect("diagnosable");
            assert!(
                (got - k).abs() < tol,
                "k = {k}: estimated {got} (tolerance {tol})"
            );
            assert_eq!(d.draws, s);
        }
    }

    #[test]
    fn light_tails_stay_below_one_half() {
        let mut r = rng(30);
        // Uniform (bounded, k = -1), exponential (k = 0), |normal| (k = 0).
        let gens: [&dyn Fn(&mut Rng) -> f64; 3] = [
            &|r| r.uniform() as f64,
            &|r| -(1.0 - r.uniform() as f64).ln(),
            &|r| {
                let (a, b) = (1.0 - r.uniform() as f64, r.uniform() as f64);
                ((-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()).abs()
            },
        ];
        for g in gens {
            let mut pool = Pool::new();
            for _ in 0..300 {
                let mut t = Top::default();
                for _ in 0..48 {
                    t.add(g(&mut r));
                }
                pool.add(&t, 48.0, 1.0);
            }
            let d = pool.diagnose();
            let k = d.khat.unwrap();
            assert!(k < 0.5 && d.reliable(), "light tail estimated k = {k}");
        }
    }

    #[test]
    fn few_draws_are_not_diagnosable() {
        let mut pool = Pool::new();
        let mut t = Top::default();
        for x in 0..16 {
            t.add(x as f64);
        }
        pool.add(&t, 16.0, 1.0);
        let d = pool.diagnose();
        assert_eq!(d.khat, None);
        assert!(!d.reliable());
        // Many pixels, each with too few draws of its own: not diagnosable either.
        let mut pool = Pool::new();
        for _ in 0..1000 {
            pool.add(&t, 15.0, 1.0);
        }
        assert_eq!(pool.diagnose().khat, None);
    }

    #[test]
    fn pools_joined_diagnose_as_one() {
        // A region's pool built in parts and joined (`absorb`) equals one pool of all pixels.
        let mut r = rng(40);
        let tops: Vec<(Top, f64, f64)> = (0..600)
            .map(|i| {
                let mut t = Top::default();
                let draws = 20 + i % 40;
                for _ in 0..draws {
                    t.add(gpd(&mut r, 0.4));
                }
                (t, draws as f64, 0.5 + (i % 7) as f64)
            })
            .collect();
        let mut one = Pool::new();
        for (t, d, s) in &tops {
            one.add(t, *d, *s);
        }
        let mut joined = Pool::new();
        for part in tops.chunks(256) {
            let mut p = Pool::new();
            for (t, d, s) in part {
                p.add(t, *d, *s);
            }
            joined.absorb(p);
        }
        let (a, b) = (one.diagnose(), joined.diagnose());
        assert!(a.khat.is_some());
        assert_eq!(a, b);
    }

    /// A region's pool keeps no more than the diagnosis reads: 20 000 pixels of 16 draws
    /// (TOP of each kept) hold 160 000 values, of which the pool keeps those above the
    /// largest value any pixel dropped below (and at most twice as many between prunes).
    /// The diagnosis is the unpruned pool's, bit for bit.
    #[test]
    fn a_pool_keeps_only_what_its_diagnosis_reads() {
        let mut r = rng(41);
        let mut pool = Pool::new();
        // The same pixels into a pool told its draws beforehand, in parts as a region's.
        let mut capped = Pool::capped(20_000.0 * 16.0);
        let mut part = Pool::capped(20_000.0 * 16.0);
        let mut all = Vec::new();
        let mut floor = f64::NEG_INFINITY;
        let (mut draws, mut fewest) = (0.0, f64::INFINITY);
        for i in 0..20_000 {
            let mut t = Top::default();
            for _ in 0..16 {
                t.add(gpd(&mut r, 0.3));
            }
            let scale = 1.0 + (i % 5) as f64;
            pool.add(&t, 16.0, scale);
            part.add(&t, 16.0, scale);
            if i % 256 == 255 {
                capped.absorb(std::mem::replace(&mut part, Pool::capped(20_000.0 * 16.0)));
            }
            all.extend(t.values().iter().map(|&x| x as f64 * scale));
            floor = floor.max(*t.values().last().unwrap() as f64 * scale);
            draws += 16.0;
            fewest = f64::min(fewest, 16.0);
        }
        let exact = all.iter().filter(|&&x| x >= floor).count();
        // This pool's values are mostly below the floor, and the pool keeps few of them.
        assert!(
            8 * exact < all.len(),
            "{exact} of {} above the floor",
            all.len()
        );
        assert!(
            pool.values.len() <= 2 * exact.max(1024),
            "{} kept, {exact} above the floor",
            pool.values.len()
        );
        let mut unpruned = Pool {
            values: all,
            exact_above: floor,
            pruned_at: usize::MAX,
            cap: usize::MAX,
            draws,
            fewest,
        };
        capped.absorb(part);
        // It keeps at most the tail's length and one (a few thousand) past a prune.
        assert!(
            capped.values.len() <= 2 * capped.cap.max(1024),
            "{}",
            capped.values.len()
        );
        let (a, b, c) = (pool.diagnose(), unpruned.diagnose(), capped.diagnose());
        assert!(a.khat.is_some());
        assert_eq!(a.khat.map(f64::to_bits), b.khat.map(f64::to_bits));
        assert_eq!(c.khat.map(f64::to_bits), b.khat.map(f64::to_bits));
        assert_eq!(a.draws, b.draws);
        assert_eq!(c.draws, b.draws);
    }

    #[test]
    fn pooled_tail_uses_only_exact_values() {
        // One pixel holds many large draws: only its TOP are kept, so the pool is exact only
        // down to its TOP-th value, and the fit may use no more than that.
        let mut r = rng(40);
        let small = |pool: &mut Pool, r: &mut Rng| {
            for _ in 0..100 {
                let mut t = Top::default();
                for _ in 0..16 {
                    t.add(gpd(r, 0.1));
                }
                pool.add(&t, 16.0, 1.0);
            }
        };
        // The small pixels alone are diagnosable.
        let mut alone = Pool::new();
        small(&mut alone, &mut r);
        assert!(alone.diagnose().khat.is_some());
        let mut pool = Pool::new();
        let mut big = Top::default();
        for x in 0..1000 {
            big.add(1000.0 + x as f64);
        }
        pool.add(&big, 1000.0, 1.0);
        small(&mut pool, &mut r);
        // 8 exact values: fewer than 10 tail draws, so not diagnosable.
        assert_eq!(pool.diagnose().khat, None);
    }

    #[test]
    fn thresholds_follow_the_sample_size() {
        assert!((threshold(48.0) - (1.0 - 1.0 / 48f64.log10())).abs() < 1e-12);
        assert!((threshold(48.0) - 0.405).abs() < 0.01);
        assert_eq!(threshold(1e6), 0.7);
        assert_eq!(tail_length(10_000.0), 300);
        assert_eq!(tail_length(100.0), 20);
    }
}
