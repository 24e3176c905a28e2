//! The three-term noise law of BDPM, per pixel (`docs/noise-model.md` is the contract).
//!
//! One iteration gives pixel p a matrix C_ij (light path i, camera path j), luminance only.
//! `PixelGather` receives the merges of one pixel sparsely — light paths that never touched
//! the pixel are accounted for in closed form — and `IterEstimates` holds that iteration's
//! unbiased estimates of L, Cm = <<C^2>>, B = <<C>_F^2>_B, F = <<C>_B^2>_F and L^2. The
//! accumulator averages them over iterations; the law
//!     sigma^2 = alpha/(NF n) + beta/n + phi/NF,
//!     alpha = Cm - B - F + L^2, beta = B - L^2, phi = F - L^2,
//! predicts the noise at any counts, and its Fig. 3 form gives the interaction, camera and
//! light terms shown and exported.

/// Which estimator of B and F the derived quantities use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// All-pairs U-statistics (default; never noisier than the split).
    #[default]
    U,
    /// The paper's odd/even split.
    Split,
}

impl Estimator {
    /// Its name in the EXR header and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::U => "u",
            Estimator::Split => "split",
        }
    }
}

/// One iteration's estimates for one pixel. `None`: not estimable at these counts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IterEstimates {
    pub s: f64,
    pub cm: f64,
    pub b_u: Option<f64>,
    pub f_u: Option<f64>,
    pub l2_u: Option<f64>,
    pub b_split: Option<f64>,
    pub f_split: Option<f64>,
    /// The largest per-camera-path summands of B_U (its tail; empty where NF < 2), of
    /// `camera_paths`.
    pub camera_top: tail::Top,
    pub camera_paths: u32,
    /// The nested-radius differences of S: [S(r) - S(r/sqrt2), S(r/sqrt2) - S(r/2)], the
    /// same merges counted within the smaller radii with their kernels (analysis/bias.rs).
    pub nested: [f64; 2],
}

/// Estimates computed directly from a dense matrix `c[i][j]` (NF rows, n columns):
/// the definitions of noise-model.md §3, used to test the sparse path.
pub fn estimates_dense(c: &[Vec<f64>]) -> IterEstimates {
    let nf = c.len();
    let n = c[0].len();
    let (nff, nn) = (nf as f64, n as f64);
    let a: Vec<f64> = (0..n).map(|j| (0..nf).map(|i| c[i][j]).sum()).collect();
    let q: Vec<f64> = (0..n)
        .map(|j| (0..nf).map(|i| c[i][j] * c[i][j]).sum())
        .collect();
    let b: Vec<f64> = (0..nf).map(|i| c[i].iter().sum()).collect();
    let r: Vec<f64> = (0..nf).map(|i| c[i].iter().map(|x| x * x).sum()).collect();
    let sa: f64 = a.iter().sum();
    let sq: f64 = q.iter().sum();
    let mut e = IterEstimates {
        s: sa / (nff * nn),
        cm: sq / (nff * nn),
        camera_paths: n as u32,
        ..Default::default()
    };
    if nf >= 2 {
        e.b_u = Some((0..n).map(|j| a[j] * a[j] - q[j]).sum::<f64>() / (nn * nff * (nff - 1.0)));
        for j in 0..n {
            e.camera_top.add((a[j] * a[j] - q[j]) / (nff * (nff - 1.0)));
        }
        let (nf1, nf2) = (nf.div_ceil(2) as f64, (nf / 2) as f64);
        e.b_split = Some(
            (0..n)
                .map(|j| {
                    let even: f64 = (0..nf).step_by(2).map(|i| c[i][j]).sum();
                    let odd: f64 = (1..nf).step_by(2).map(|i| c[i][j]).sum();
                    (even / nf1) * (odd / nf2)
                })
                .sum::<f64>()
                / nn,
        );
    }
    if n >= 2 {
        e.f_u = Some((0..nf).map(|i| b[i] * b[i] - r[i]).sum::<f64>() / (nff * nn * (nn - 1.0)));
        let (n1, n2) = (n.div_ceil(2) as f64, (n / 2) as f64);
        e.f_split = Some(
            (0..nf)
                .map(|i| {
                    let even: f64 = (0..n).step_by(2).map(|j| c[i][j]).sum();
                    let odd: f64 = (1..n).step_by(2).map(|j| c[i][j]).sum();
                    (even / n1) * (odd / n2)
                })
                .sum::<f64>()
                / nff,
        );
    }
    if nf >= 2 && n >= 2 {
        let sa2: f64 = a.iter().map(|x| x * x).sum();
        let sb2: f64 = b.iter().map(|x| x * x).sum();
        e.l2_u = Some((sa * sa - sa2 - sb2 + sq) / (nff * (nff - 1.0) * nn * (nn - 1.0)));
    }
    e
}

/// Running sum, sum of squares and count.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    pub n: f64,
    pub sum: f64,
    pub sum2: f64,
}

impl Moments {
    #[inline]
    pub fn add(&mut self, x: f64) {
        self.n += 1.0;
        self.sum += x;
        self.sum2 += x * x;
    }
    pub fn mean(&self) -> Option<f64> {
        (self.n > 0.0).then(|| self.sum / self.n)
    }
    /// Unbiased sample variance.
    pub fn variance(&self) -> Option<f64> {
        (self.n >= 2.0)
            .then(|| ((self.sum2 - self.sum * self.sum / self.n) / (self.n - 1.0)).max(0.0))
    }
    /// Standard error of the mean.
    pub fn std_error(&self) -> Option<f64> {
        self.variance().map(|v| (v / self.n).sqrt())
    }
}

/// Sums of one block of iterations (or of several): counts and sums of the per-iteration
/// estimates. Counts: all iterations (the image), those with estimates, those where B, F
/// and L^2 were estimable, and those since the counts last changed (the measured variance).
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Zeroable)]
pub struct Sums {
    pub n: [f64; 6],
    pub x: [f64; 9],
    /// Sums over all iterations of the nested-radius differences (`IterEstimates::nested`;
    /// zero where nothing was merged, and for the path tracer).
    pub d: [f64; 2],
}

/// Index into `Sums::n`.
pub mod count {
    pub const ALL: usize = 0;
    pub const EST: usize = 1;
    pub const B: usize = 2;
    pub const F: usize = 3;
    pub const L2: usize = 4;
    pub const MEAS: usize = 5;
}

/// Index into `Sums::x`.
pub mod sum {
    pub const S: usize = 0;
    pub const CM: usize = 1;
    pub const L2: usize = 2;
    pub const B_U: usize = 3;
    pub const F_U: usize = 4;
    pub const B_SPLIT: usize = 5;
    pub const F_SPLIT: usize = 6;
    /// S and S^2 since the counts last changed.
    pub const S_MEAS: usize = 7;
    pub const S2_MEAS: usize = 8;
}

impl Sums {
    pub fn add(&mut self, o: &Sums) {
        for k in 0..6 {
            self.n[k] += o.n[k];
        }
        for k in 0..9 {
            self.x[k] += o.x[k];
        }
        for k in 0..2 {
            self.d[k] += o.d[k];
        }
    }
    pub fn minus(&self, o: &Sums) -> Sums {
        let mut r = *self;
        for k in 0..6 {
            r.n[k] -= o.n[k];
        }
        for k in 0..9 {
            r.x[k] -= o.x[k];
        }
        for k in 0..2 {
            r.d[k] -= o.d[k];
        }
        r
    }
    fn mean(&self, x: usize, n: usize) -> Option<f64> {
        (self.n[n] > 0.0).then(|| self.x[x] / self.n[n])
    }
    /// Mean S over all iterations (L).
    pub fn l(&self) -> f64 {
        self.mean(sum::S, count::ALL).unwrap_or(0.0)
    }
    /// Sample variance of S since the counts last changed (the measured variance).
    pub fn var_measured(&self) -> Option<f64> {
        let n = self.n[count::MEAS];
        (n >= 2.0).then(|| {
            let s = self.x[sum::S_MEAS];
            ((self.x[sum::S2_MEAS] - s * s / n) / (n - 1.0)).max(0.0)
        })
    }
    /// The count-independent moments: L, Cm, B, F, L^2.
    pub fn moments(&self, est: Estimator) -> RawMoments {
        let l = self.l();
        let l2 = self.mean(sum::L2, count::L2).unwrap_or_else(|| {
            // No iteration had n >= 2 and NF >= 2: (mean S)^2 less its bias var(S)/NI.
            let v = self.var_measured().map_or(0.0, |v| v / self.n[count::ALL]);
            l * l - v
        });
        let (b, f) = match est {
            Estimator::U => (self.mean(sum::B_U, count::B), self.mean(sum::F_U, count::F)),
            Estimator::Split => (
                self.mean(sum::B_SPLIT, count::B),
                self.mean(sum::F_SPLIT, count::F),
            ),
        };
        RawMoments {
            l,
            cm: self.mean(sum::CM, count::EST).unwrap_or(0.0),
            b,
            f,
            l2,
        }
    }
}

/// The largest draws of what each term averages. Light and interaction values can be
/// negative: both tails.
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Zeroable)]
pub struct Tails {
    /// Per-camera-path summands of B_U (the camera term's draws).
    pub camera: tail::Top,
    /// Per-iteration F - L^2 (light) and Cm - L^2 (interaction): [upper, lower (negated)].
    pub light: [tail::Top; 2],
    pub interaction: [tail::Top; 2],
    /// Per-iteration S.
    pub s: tail::Top,
    /// Draws of the camera series, of the light and interaction series, of S.
    pub camera_draws: u32,
    pub pair_draws: u32,
    pub s_draws: u32,
}

impl Tails {
    /// The six tail lists, in the state file's order: camera, light upper and lower,
    /// interaction upper and lower, S.
    pub fn tops(&self) -> [&tail::Top; 6] {
        [
            &self.camera,
            &self.light[0],
            &self.light[1],
            &self.interaction[0],
            &self.interaction[1],
            &self.s,
        ]
    }

    /// The six tail lists, mutable, in the order of `tops`.
    pub fn tops_mut(&mut self) -> [&mut tail::Top; 6] {
        let [l0, l1] = &mut self.light;
        let [i0, i1] = &mut self.interaction;
        [&mut self.camera, l0, l1, i0, i1, &mut self.s]
    }
}

/// Everything accumulated for one pixel but its blocks: the image, the running total of its
/// blocks, and the tails. 24 + 136 + 228 = 388 bytes, 392 aligned; with its [`BLOCKS`]
/// blocks' sums of 44 bytes (kept in [`Accum`]'s planes, their counts once a plane where the
/// pixels agree) 1096 bytes a pixel (tested).
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Zeroable)]
pub struct PixelAccum {
    pub rgb: [f64; 3],
    /// The sum of the blocks.
    pub total: Sums,
    pub tails: Tails,
}

impl Default for PixelAccum {
    fn default() -> Self {
        bytemuck::Zeroable::zeroed()
    }
}

impl PixelAccum {
    /// Add one iteration's estimates; `block` is the iteration's block of this pixel.
    pub fn add(&mut self, block: BlockMut<'_>, rgb: [f64; 3], e: &IterEstimates) {
        let mut d = Self::image_delta(e.s, e.nested);
        d.n[count::EST] = 1.0;
        d.x[sum::CM] = e.cm;
        if let Some(x) = e.l2_u {
            d.n[count::L2] = 1.0;
            d.x[sum::L2] = x;
        }
        if let (Some(u), Some(sp)) = (e.b_u, e.b_split) {
            d.n[count::B] = 1.0;
            d.x[sum::B_U] = u;
            d.x[sum::B_SPLIT] = sp;
            self.tails.camera.merge(&e.camera_top);
        }
        if let (Some(u), Some(sp)) = (e.f_u, e.f_split) {
            d.n[count::F] = 1.0;
            d.x[sum::F_U] = u;
            d.x[sum::F_SPLIT] = sp;
        }
        self.apply(block, rgb, &d, e.s);
        let t = &mut self.tails;
        if e.b_u.is_some() {
            t.camera_draws = t.camera_draws.saturating_add(e.camera_paths);
        }
        if let (Some(l2), Some(f)) = (e.l2_u, e.f_u) {
            let (light, inter) = (f - l2, e.cm - l2);
            t.light[0].add(light);
            t.light[1].add(-light);
            t.interaction[0].add(inter);
            t.interaction[1].add(-inter);
            t.pair_draws = t.pair_draws.saturating_add(1);
        }
    }

    /// Add the image only (the reference path tracer).
    pub fn add_image_only(&mut self, block: BlockMut<'_>, rgb: [f64; 3], s: f64) {
        self.add_image(block, rgb, s, [0.0; 2]);
    }

    /// Add the image and its nested-radius differences (stats switched off).
    pub fn add_image(&mut self, block: BlockMut<'_>, rgb: [f64; 3], s: f64, nested: [f64; 2]) {
        let d = Self::image_delta(s, nested);
        self.apply(block, rgb, &d, s);
    }

    /// One iteration's image part: its count and S, S, S^2 since the counts changed, and
    /// the nested-radius differences.
    #[inline(always)]
    fn image_delta(s: f64, nested: [f64; 2]) -> Sums {
        let mut d = Sums {
            d: nested,
            ..Sums::default()
        };
        d.n[count::ALL] = 1.0;
        d.n[count::MEAS] = 1.0;
        d.x[sum::S] = s;
        d.x[sum::S_MEAS] = s;
        d.x[sum::S2_MEAS] = s * s;
        d
    }

    /// Add one iteration's sums `d` to its block and to the running total.
    #[inline(always)]
    fn apply(&mut self, b: BlockMut<'_>, rgb: [f64; 3], d: &Sums, s: f64) {
        for k in 0..3 {
            self.rgb[k] += rgb[k];
        }
        b.add(d);
        self.total.add(d);
        self.tails.s.add(s);
        self.tails.s_draws = self.tails.s_draws.saturating_add(1);
    }

    /// All blocks summed (kept as a running total: every statistic starts from it, and
    /// summing 16 blocks of every pixel each time cost a quarter of a short run).
    #[inline]
    pub fn totals(&self) -> Sums {
        self.total
    }

    pub fn iterations(&self) -> f64 {
        self.total.n[count::ALL]
    }

    pub fn mean_rgb(&self) -> [f64; 3] {
        let n = self.iterations().max(1.0);
        [self.rgb[0] / n, self.rgb[1] / n, self.rgb[2] / n]
    }

    /// The count-independent moments: L, Cm, B, F, L^2.
    pub fn moments(&self, est: Estimator) -> RawMoments {
        self.totals().moments(est)
    }

    /// Derived quantities at the counts (nf, n) without their standard errors (the maps,
    /// the EXR layers and the probe need only the values).
    pub fn values(&self, est: Estimator, nf: f64, n: f64) -> PixelNoise {
        self.moments_and_values(est, nf, n).1
    }

    /// `moments` and `values` together (the EXR writes both; they share the moments).
    pub fn moments_and_values(&self, est: Estimator, nf: f64, n: f64) -> (RawMoments, PixelNoise) {
        let t = self.totals();
        let m = t.moments(est);
        let terms = m.terms(nf, n);
        let v = PixelNoise {
            l: m.l,
            terms,
            terms_se: [None; 3],
            var_predicted: terms.map(|t| t.iter().sum()),
            var_predicted_se: None,
            var_measured: t.var_measured(),
            var_measured_se: None,
            iterations: t.n[count::ALL],
        };
        (m, v)
    }
}

/// The block of iteration `iteration`.
#[inline]
pub fn block_of(iteration: u64) -> usize {
    (iteration % BLOCKS as u64) as usize
}

/// Forget what depends on the counts in a pixel's running total (`restart_block`'s part).
fn restart_total(a: &mut PixelAccum) {
    a.total.n[count::MEAS] = 0.0;
    a.total.x[sum::S_MEAS] = 0.0;
    a.total.x[sum::S2_MEAS] = 0.0;
}

/// One pixel's accumulator with its blocks, held by value: a record of a state file, or a
/// pixel accumulated alone (tests).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PixelRecord {
    pub core: PixelAccum,
    pub blocks: [Block; BLOCKS],
}

impl PixelRecord {
    /// Add iteration `iteration`'s estimates.
    pub fn add(&mut self, iteration: u64, rgb: [f64; 3], e: &IterEstimates) {
        let b = BlockMut::Whole(&mut self.blocks[block_of(iteration)]);
        self.core.add(b, rgb, e);
    }

    /// Add iteration `iteration`'s image only.
    pub fn add_image_only(&mut self, iteration: u64, rgb: [f64; 3], s: f64) {
        let b = BlockMut::Whole(&mut self.blocks[block_of(iteration)]);
        self.core.add_image_only(b, rgb, s);
    }

    /// The record read as the statistics read a pixel.
    pub fn view(&self) -> Pixel<'_> {
        Pixel {
            core: &self.core,
            src: Src::Record(&self.blocks),
        }
    }

    /// Forget what depends on the counts: the measured variance (`Accum::restart_measured`).
    pub fn restart_measured(&mut self) {
        self.blocks.iter_mut().for_each(restart_block);
        restart_total(&mut self.core);
    }
}

impl std::ops::Deref for PixelRecord {
    type Target = PixelAccum;
    fn deref(&self) -> &PixelAccum {
        &self.core
    }
}

/// A pixel's accumulator and its blocks, as the statistics read them. It reads as its
/// [`PixelAccum`] (`Deref`), and [`Pixel::block`] gives block g.
#[derive(Clone, Copy, Debug)]
pub struct Pixel<'a> {
    core: &'a PixelAccum,
    src: Src<'a>,
}

/// Where a [`Pixel`]'s blocks are.
#[derive(Clone, Copy, Debug)]
enum Src<'a> {
    /// A record's own.
    Record(&'a [Block; BLOCKS]),
    /// Pixel p of an image's planes.
    Image(&'a Accum, usize),
}

impl std::ops::Deref for Pixel<'_> {
    type Target = PixelAccum;
    fn deref(&self) -> &PixelAccum {
        self.core
    }
}

impl<'a> Pixel<'a> {
    /// The pixel's sums of the iterations i with i mod BLOCKS = g, with their counts.
    #[inline(always)]
    pub fn block(&self, g: usize) -> Block {
        match self.src {
            Src::Record(b) => b[g],
            Src::Image(a, p) => a.block(p, g),
        }
    }

    /// The counts of block g.
    #[inline(always)]
    pub fn counts(&self, g: usize) -> [u32; 6] {
        match self.src {
            Src::Record(b) => b[g].n,
            Src::Image(a, p) => a.counts(p, g),
        }
    }

    /// The blocks that hold the pixel's iterations, with their numbers, in order: reading
    /// stops once the blocks read hold its total count (the rest are empty: every count of a
    /// block is at most its iterations, and an empty block adds nothing).
    pub fn filled_blocks(&self) -> impl Iterator<Item = (usize, Block)> + 'a {
        let (this, total) = (*self, self.total.n[count::ALL]);
        let mut seen = 0.0;
        (0..BLOCKS).map_while(move |g| {
            (seen != total).then(|| {
                let b = this.block(g);
                seen += b.n[count::ALL] as f64;
                (g, b)
            })
        })
    }

    /// A copy of the accumulator and its blocks.
    pub fn record(&self) -> PixelRecord {
        PixelRecord {
            core: *self.core,
            blocks: std::array::from_fn(|g| self.block(g)),
        }
    }

    /// Derived quantities at the counts (nf, n), with delete-one-block jackknife standard
    /// errors (jackknife.rs).
    pub fn derive(&self, est: Estimator, nf: f64, n: f64) -> PixelNoise {
        let core = self.core;
        let t = core.totals();
        let m = t.moments(est);
        let terms = m.terms(nf, n);
        let measured = t.var_measured();
        // [interaction, camera, light, predicted, measured] from a set of sums.
        let theta = |s: &Sums| -> [Option<f64>; 5] {
            let tm = s.moments(est).terms(nf, n);
            [
                tm.map(|t| t[0]),
                tm.map(|t| t[1]),
                tm.map(|t| t[2]),
                tm.map(|t| t.iter().sum()),
                s.var_measured(),
            ]
        };
        let full = theta(&t);
        let minus: Vec<(f64, f64, [Option<f64>; 5])> = (0..BLOCKS)
            .map(|g| self.block(g))
            .map(|b| {
                (
                    b.n[count::ALL] as f64,
                    b.n[count::MEAS] as f64,
                    theta(&t.minus(&b.sums())),
                )
            })
            .collect();
        let se = |k: usize| -> Option<f64> {
            let f = full[k]?;
            let reps: Option<Vec<(f64, f64)>> = minus
                .iter()
                .map(|(m, mm, v)| {
                    let m = if k == 4 { *mm } else { *m };
                    if m == 0.0 {
                        Some((0.0, 0.0))
                    } else {
                        v[k].map(|x| (m, x))
                    }
                })
                .collect();
            jackknife::jackknife(f, &reps?).map(|j| j.se)
        };
        PixelNoise {
            l: m.l,
            terms,
            terms_se: [se(0), se(1), if n <= 1.0 { Some(0.0) } else { se(2) }],
            var_predicted: terms.map(|t| t.iter().sum()),
            var_predicted_se: se(3),
            var_measured: measured,
            var_measured_se: se(4),
            iterations: t.n[count::ALL],
        }
    }
}

/// Count-independent moment estimates of one pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawMoments {
    pub l: f64,
    pub cm: f64,
    pub b: Option<f64>,
    pub f: Option<f64>,
    pub l2: f64,
}

impl RawMoments {
    /// (alpha, beta, phi) of the equivalent form; None where B or F was never estimable.
    pub fn abp(&self) -> Option<[f64; 3]> {
        let (b, f) = (self.b?, self.f?);
        Some([self.cm - b - f + self.l2, b - self.l2, f - self.l2])
    }

    /// The Fig. 3 terms [interaction, camera, light] (variances, raw: may be < 0) at (nf, n).
    /// A term whose coefficient vanishes (light at n = 1, camera at NF = 1) is exactly 0
    /// even where its moment is not estimable.
    pub fn terms(&self, nf: f64, n: f64) -> Option<[f64; 3]> {
        let interaction = (self.cm - self.l2) / (nf * n);
        let camera = if nf <= 1.0 {
            0.0
        } else {
            (1.0 - 1.0 / nf) * (self.b? - self.l2) / n
        };
        let light = if n <= 1.0 {
            0.0
        } else {
            (1.0 - 1.0 / n) * (self.f? - self.l2) / nf
        };
        Some([interaction, camera, light])
    }

    /// Predicted per-iteration standard deviation at other counts ("what-if").
    pub fn sigma_at(&self, nf: f64, n: f64) -> Option<f64> {
        self.terms(nf, n)
            .map(|t| t.iter().sum::<f64>().max(0.0).sqrt())
    }
}

/// Per-pixel noise at the current counts: variances, with standard errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelNoise {
    pub l: f64,
    pub terms: Option<[f64; 3]>,
    pub terms_se: [Option<f64>; 3],
    pub var_predicted: Option<f64>,
    pub var_predicted_se: Option<f64>,
    pub var_measured: Option<f64>,
    pub var_measured_se: Option<f64>,
    pub iterations: f64,
}

impl PixelNoise {
    pub fn sigma_predicted(&self) -> Option<f64> {
        self.var_predicted.map(|v| v.max(0.0).sqrt())
    }
    pub fn sigma_measured(&self) -> Option<f64> {
        self.var_measured.map(f64::sqrt)
    }
}

mod accum;
mod block;
pub mod gather;
pub mod jackknife;
pub mod region;
pub mod tail;

pub use accum::{Accum, Row};
use block::restart_block;
pub use block::{Block, BlockMut, BlockSums};
pub use gather::{MergeSink, PixelGather};
pub use jackknife::BLOCKS;
pub use region::{region_stats, Est, RegionStats};

#[cfg(test)]
mod tests;
