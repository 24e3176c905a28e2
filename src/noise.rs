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
        ..Default::default()
    };
    if nf >= 2 {
        e.b_u = Some((0..n).map(|j| a[j] * a[j] - q[j]).sum::<f64>() / (nn * nff * (nff - 1.0)));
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

/// Sparse per-pixel gathering of one iteration's C_ij = E_j + M_ij.
///
/// Camera paths must be fed in order j = 0, 1, ..; within path j, merges with any light
/// path in any order. Work is O(merges) plus O(n), never O(NF): each light path met in the
/// pixel gets one entry, found through a small open-addressing index (load at most 1/2)
/// whose slots hold the key and the entry together, so a probe reads one word; only used
/// slots are cleared.
#[derive(Default)]
pub struct PixelGather {
    nf: u64,
    n: usize,
    e: Vec<f64>,
    am: Vec<f64>,
    am_even_light: Vec<f64>,
    qm: Vec<f64>,
    /// One per light path met in the pixel.
    entries: Vec<Entry>,
    /// (light path << 32) | entry, or EMPTY.
    index: Vec<u64>,
    shift: u32,
}

/// A light path i met in the pixel: 32 bytes, half a cache line. (sum_j M_ij^2 needs no
/// entry: it is sum_j q_j.)
#[derive(Clone, Copy)]
struct Entry {
    /// M_ij of the camera path j = `cur_j` being summed (complete once a later camera path
    /// meets the light path).
    cur: f64,
    /// sum_j M_ij and the sum over even j, of the complete elements.
    m: f64,
    m_even: f64,
    cur_j: u32,
    /// Its slot in `index`, to clear it.
    slot: u32,
}

impl Entry {
    /// Close the element (i, cur_j) when `t` = 1 (add the complete M_ij to the light
    /// path's sums); add zeros when `t` = 0. A factor, not a branch: in the merge loop
    /// whether a camera path is new to the entry is as likely as not.
    #[inline(always)]
    fn close(&mut self, t: f64, qm: &mut [f64]) {
        let v = self.cur * t;
        self.m += v;
        self.m_even += v * (1 - self.cur_j % 2) as f64;
        qm[self.cur_j as usize] += v * v;
    }
}

const EMPTY: u64 = u64::MAX;
/// Slots of the index of an empty pixel.
const MIN_INDEX: usize = 1024;

impl PixelGather {
    pub fn new() -> Self {
        Self::default()
    }

    /// Start a pixel with NF light paths and n camera paths.
    pub fn begin(&mut self, nf: u64, n: usize) {
        assert!(nf < u32::MAX as u64, "light path indices must fit 32 bits");
        self.nf = nf;
        self.n = n;
        for v in [
            &mut self.e,
            &mut self.am,
            &mut self.am_even_light,
            &mut self.qm,
        ] {
            v.clear();
            v.resize(n, 0.0);
        }
        if self.index.is_empty() {
            self.index = vec![EMPTY; MIN_INDEX];
            self.shift = 32 - MIN_INDEX.trailing_zeros();
        }
        self.entries.clear();
    }

    /// Light-path-independent contribution of camera path j (emission seen directly).
    #[inline]
    pub fn emission(&mut self, j: usize, e: f64) {
        self.e[j] += e;
    }

    /// A merge of light path `i` with camera path `j`, luminance `y` (already MIS-weighted).
    #[inline]
    pub fn merge(&mut self, j: usize, i: u32, y: f64) {
        self.merges(&[(j as u32, i, y)]);
    }

    /// Merges (camera path j, light path i, luminance y), in order of j. Per camera path
    /// sums are kept in registers while j stays the same (a memory round trip per merge
    /// would chain every merge to the one before).
    pub fn merges(&mut self, merges: &[(u32, u32, f64)]) {
        let Some(&(mut cj, _, _)) = merges.first() else {
            return;
        };
        let (mut a, mut a_even) = (0.0, 0.0);
        for &(j, i, y) in merges {
            if j != cj {
                self.am[cj as usize] += a;
                self.am_even_light[cj as usize] += a_even;
                (a, a_even, cj) = (0.0, 0.0, j);
            }
            a += y;
            a_even += if i.is_multiple_of(2) { y } else { 0.0 };
            self.add(j, i, y);
        }
        self.am[cj as usize] += a;
        self.am_even_light[cj as usize] += a_even;
    }

    /// Add y to M_ij in the light path's entry.
    #[inline(always)]
    fn add(&mut self, j: u32, i: u32, y: f64) {
        let mask = self.index.len() - 1;
        let mut h = (i.wrapping_mul(0x9E37_79B1) >> self.shift) as usize;
        loop {
            let slot = self.index[h];
            if (slot >> 32) as u32 == i {
                let en = &mut self.entries[slot as u32 as usize];
                let t = (en.cur_j != j) as u32 as f64;
                en.close(t, &mut self.qm);
                en.cur = en.cur * (1.0 - t) + y;
                en.cur_j = j;
                return;
            }
            if slot == EMPTY {
                self.index[h] = ((i as u64) << 32) | self.entries.len() as u64;
                self.entries.push(Entry {
                    cur: y,
                    m: 0.0,
                    m_even: 0.0,
                    cur_j: j,
                    slot: h as u32,
                });
                if self.entries.len() * 2 > self.index.len() {
                    self.grow();
                }
                return;
            }
            h = (h + 1) & mask;
        }
    }

    fn grow(&mut self) {
        let size = self.index.len() * 2;
        let old = std::mem::replace(&mut self.index, vec![EMPTY; size]);
        self.shift -= 1;
        let mask = size - 1;
        for en in self.entries.iter_mut() {
            let word = old[en.slot as usize];
            let key = (word >> 32) as u32;
            let mut h = (key.wrapping_mul(0x9E37_79B1) >> self.shift) as usize;
            while self.index[h] != EMPTY {
                h = (h + 1) & mask;
            }
            self.index[h] = word;
            en.slot = h as u32;
        }
    }

    /// Finish the pixel: the iteration's estimates (noise-model.md §3, sparse form).
    pub fn finish(&mut self) -> IterEstimates {
        // sm2 = sum_i M_i^2, sr = sum_ij M_ij^2, sm12 = sum_i M_i^even M_i^odd (camera halves)
        let (mut sm2, mut sm12) = (0.0f64, 0.0f64);
        for en in self.entries.iter_mut() {
            en.close(1.0, &mut self.qm);
            sm2 += en.m * en.m;
            sm12 += en.m_even * (en.m - en.m_even);
            self.index[en.slot as usize] = EMPTY;
        }
        let sr: f64 = self.qm.iter().sum();
        // One bright pixel can grow the index a hundredfold; do not make the pixels after
        // it probe a table that no longer fits the cache.
        if self.index.len() > 4 * MIN_INDEX && self.index.len() > 8 * self.entries.len() {
            self.index = vec![EMPTY; MIN_INDEX];
            self.shift = 32 - MIN_INDEX.trailing_zeros();
        }
        let n = self.n;
        let nf = self.nf as f64;
        let nn = n as f64;
        let (mut sa, mut sa2, mut sq, mut bu_num, mut bs) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut e_tot, mut e2, mut e_even, mut sm, mut sm_even_cam, mut sem) =
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let nf1 = self.nf.div_ceil(2) as f64;
        let nf2 = (self.nf / 2) as f64;
        for j in 0..n {
            let (e, am) = (self.e[j], self.am[j]);
            let a = nf * e + am;
            let q = nf * e * e + 2.0 * e * am + self.qm[j];
            sa += a;
            sa2 += a * a;
            sq += q;
            bu_num += a * a - q;
            if self.nf >= 2 {
                let a1 = nf1 * e + self.am_even_light[j];
                let a2 = nf2 * e + (am - self.am_even_light[j]);
                bs += (a1 / nf1) * (a2 / nf2);
            }
            e_tot += e;
            e2 += e * e;
            sm += am;
            sem += e * am;
            if j % 2 == 0 {
                e_even += e;
                sm_even_cam += am;
            }
        }
        let mut out = IterEstimates {
            s: sa / (nf * nn),
            cm: sq / (nf * nn),
            ..Default::default()
        };
        if self.nf >= 2 {
            out.b_u = Some(bu_num / (nn * nf * (nf - 1.0)));
            out.b_split = Some(bs / nn);
        }
        if n >= 2 {
            let sb2 = nf * e_tot * e_tot + 2.0 * e_tot * sm + sm2;
            let sr_all = nf * e2 + 2.0 * sem + sr;
            out.f_u = Some((sb2 - sr_all) / (nf * nn * (nn - 1.0)));
            let e_odd = e_tot - e_even;
            let cross =
                nf * e_even * e_odd + e_even * (sm - sm_even_cam) + e_odd * sm_even_cam + sm12;
            let (n1, n2) = (n.div_ceil(2) as f64, (n / 2) as f64);
            out.f_split = Some(cross / (nf * n1 * n2));
            if self.nf >= 2 {
                out.l2_u = Some((sa * sa - sa2 - sb2 + sq) / (nf * (nf - 1.0) * nn * (nn - 1.0)));
            }
        }
        out
    }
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

/// Mean and covariance of per-iteration (alpha, beta, phi), for standard errors of any
/// linear combination (each term, the predicted variance).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cov3 {
    pub n: f64,
    pub sum: [f64; 3],
    /// xx, yy, zz, xy, xz, yz
    pub prod: [f64; 6],
}

impl Cov3 {
    #[inline]
    pub fn add(&mut self, v: [f64; 3]) {
        self.n += 1.0;
        for k in 0..3 {
            self.sum[k] += v[k];
        }
        self.prod[0] += v[0] * v[0];
        self.prod[1] += v[1] * v[1];
        self.prod[2] += v[2] * v[2];
        self.prod[3] += v[0] * v[1];
        self.prod[4] += v[0] * v[2];
        self.prod[5] += v[1] * v[2];
    }

    /// Standard error of the mean of c . v.
    pub fn std_error(&self, c: [f64; 3]) -> Option<f64> {
        if self.n < 2.0 {
            return None;
        }
        let n = self.n;
        let m = [self.sum[0] / n, self.sum[1] / n, self.sum[2] / n];
        let cov = |a: usize, b: usize, p: usize| (self.prod[p] - n * m[a] * m[b]) / (n - 1.0);
        let s = [
            [cov(0, 0, 0), cov(0, 1, 3), cov(0, 2, 4)],
            [cov(0, 1, 3), cov(1, 1, 1), cov(1, 2, 5)],
            [cov(0, 2, 4), cov(1, 2, 5), cov(2, 2, 2)],
        ];
        let mut var = 0.0;
        for a in 0..3 {
            for b in 0..3 {
                var += c[a] * s[a][b] * c[b];
            }
        }
        Some((var.max(0.0) / n).sqrt())
    }
}

/// Everything accumulated for one pixel over iterations (f64). 49 f64 = 392 bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PixelAccum {
    pub rgb: [f64; 3],
    /// S over all iterations (the image; L and the L^2 fallback).
    pub s: Moments,
    /// S since the counts last changed (the measured variance).
    pub s_meas: Moments,
    pub cm: Moments,
    pub l2: Moments,
    pub b_u: Moments,
    pub f_u: Moments,
    pub b_split: Moments,
    pub f_split: Moments,
    /// (alpha, beta, phi) per iteration where all were estimable, per estimator.
    pub abp_u: Cov3,
    pub abp_split: Cov3,
}

impl PixelAccum {
    pub fn add(&mut self, rgb: [f64; 3], e: &IterEstimates) {
        for k in 0..3 {
            self.rgb[k] += rgb[k];
        }
        self.s.add(e.s);
        self.s_meas.add(e.s);
        self.cm.add(e.cm);
        if let Some(x) = e.l2_u {
            self.l2.add(x);
        }
        for (acc, x) in [
            (&mut self.b_u, e.b_u),
            (&mut self.f_u, e.f_u),
            (&mut self.b_split, e.b_split),
            (&mut self.f_split, e.f_split),
        ] {
            if let Some(x) = x {
                acc.add(x);
            }
        }
        if let Some(l2) = e.l2_u {
            if let (Some(b), Some(f)) = (e.b_u, e.f_u) {
                self.abp_u.add([e.cm - b - f + l2, b - l2, f - l2]);
            }
            if let (Some(b), Some(f)) = (e.b_split, e.f_split) {
                self.abp_split.add([e.cm - b - f + l2, b - l2, f - l2]);
            }
        }
    }

    /// Add the image only (the reference path tracer, or stats switched off).
    pub fn add_image_only(&mut self, rgb: [f64; 3], s: f64) {
        for k in 0..3 {
            self.rgb[k] += rgb[k];
        }
        self.s.add(s);
        self.s_meas.add(s);
    }

    pub fn mean_rgb(&self) -> [f64; 3] {
        let n = self.s.n.max(1.0);
        [self.rgb[0] / n, self.rgb[1] / n, self.rgb[2] / n]
    }

    /// The count-independent moments: L, Cm, B, F, L^2.
    pub fn moments(&self, est: Estimator) -> RawMoments {
        let l = self.s.mean().unwrap_or(0.0);
        let l2 = self.l2.mean().unwrap_or_else(|| {
            // No iteration had n >= 2 and NF >= 2: (mean S)^2 less its bias var(S)/NI.
            let v = self.s.variance().map_or(0.0, |v| v / self.s.n);
            l * l - v
        });
        let (b, f) = match est {
            Estimator::U => (self.b_u.mean(), self.f_u.mean()),
            Estimator::Split => (self.b_split.mean(), self.f_split.mean()),
        };
        RawMoments {
            l,
            cm: self.cm.mean().unwrap_or(0.0),
            b,
            f,
            l2,
        }
    }

    /// Derived quantities at the counts (nf, n) of the current iteration.
    pub fn derive(&self, est: Estimator, nf: f64, n: f64) -> PixelNoise {
        let m = self.moments(est);
        let cov = match est {
            Estimator::U => &self.abp_u,
            Estimator::Split => &self.abp_split,
        };
        let terms = m.terms(nf, n);
        let se = |c: [f64; 3]| cov.std_error(c);
        let interaction_se = se([1.0 / (nf * n), 1.0 / (nf * n), 1.0 / (nf * n)]);
        let camera_se = se([0.0, (1.0 - 1.0 / nf) / n, 0.0]);
        let light_se = if n <= 1.0 {
            Some(0.0)
        } else {
            se([0.0, 0.0, (1.0 - 1.0 / n) / nf])
        };
        let var_se = se([1.0 / (nf * n), 1.0 / n, 1.0 / nf]);
        let measured = self.s_meas.variance();
        PixelNoise {
            l: m.l,
            terms,
            terms_se: [interaction_se, camera_se, light_se],
            var_predicted: terms.map(|t| t.iter().sum()),
            var_predicted_se: var_se,
            var_measured: measured,
            var_measured_se: measured.map(|v| v * (2.0 / (self.s_meas.n - 1.0)).sqrt()),
            iterations: self.s.n,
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

/// A value with its standard error (None: not estimable).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Est {
    pub value: Option<f64>,
    pub se: Option<f64>,
}

/// Region statistics, relative and per iteration, as in the paper's red rectangle: each
/// term is sqrt(mean over the region's pixels of term / L^2), so the three combine in
/// quadrature into the region's relative rms. Pixels with L <= 0 are left out.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RegionStats {
    pub pixels: usize,
    #[serde(rename = "L")]
    pub l: Est,
    pub term_interaction: Est,
    pub term_camera: Est,
    pub term_light: Est,
    pub sigma_predicted: Est,
    pub sigma_measured: Est,
}

/// Accumulates the mean of x_p / L_p^2 over pixels with its standard error, treating
/// pixels as independent (they share light paths, so this is an approximation).
#[derive(Default, Clone, Copy)]
struct RelMean {
    n: f64,
    sum: f64,
    var: f64,
    missing: bool,
}

impl RelMean {
    fn add(&mut self, x: Option<f64>, se: Option<f64>, l2: f64) {
        match x {
            Some(x) => {
                self.n += 1.0;
                self.sum += x / l2;
                match se {
                    Some(s) => self.var += (s / l2) * (s / l2),
                    None => self.missing = true,
                }
            }
            None => self.missing = true,
        }
    }
    /// sqrt of the mean (clamped at 0), with the delta-method standard error.
    fn root(&self) -> Est {
        if self.n == 0.0 {
            return Est::default();
        }
        let mean = self.sum / self.n;
        let v = mean.max(0.0).sqrt();
        let se = if self.missing {
            None
        } else {
            let se_mean = self.var.sqrt() / self.n;
            Some(if v > 0.0 {
                se_mean / (2.0 * v)
            } else {
                se_mean.sqrt()
            })
        };
        Est { value: Some(v), se }
    }
}

/// Region statistics over pixels given as (noise, count-of-missing-values flag).
pub fn region_stats<'a>(pixels: impl Iterator<Item = &'a PixelNoise>) -> RegionStats {
    let mut acc = [RelMean::default(); 5];
    let mut l = Moments::default();
    let mut count = 0;
    for p in pixels {
        if p.l.is_nan() || p.l <= 0.0 {
            continue;
        }
        count += 1;
        l.add(p.l);
        let l2 = p.l * p.l;
        for k in 0..3 {
            acc[k].add(p.terms.map(|t| t[k]), p.terms_se[k], l2);
        }
        acc[3].add(p.var_predicted, p.var_predicted_se, l2);
        acc[4].add(p.var_measured, p.var_measured_se, l2);
    }
    RegionStats {
        pixels: count,
        l: Est {
            value: l.mean(),
            se: l.std_error(),
        },
        term_interaction: acc[0].root(),
        term_camera: acc[1].root(),
        term_light: acc[2].root(),
        sigma_predicted: acc[3].root(),
        sigma_measured: acc[4].root(),
    }
}

#[cfg(test)]
mod tests;
