//! The image's accumulators: every pixel's totals and its interleaved iteration blocks,
//! stored plane by plane, each plane's counts held once where every pixel has the same.

use super::block::{add_kind, restart_sums};
use super::*;
use rayon::prelude::*;

/// The counts of one block plane.
#[derive(Clone, Debug)]
enum Counts {
    /// Every pixel's: a render gives every pixel the same iterations, and the same kinds of
    /// estimate wherever NB is on the same side of 2.
    Shared([u32; 6]),
    /// Each pixel's own, where they differ (an NB map with NB = 1 beside larger NB, pixels an
    /// interrupted iteration did not reach, records loaded or merged that differ).
    Own(Vec<[u32; 6]>),
}

impl Default for Counts {
    fn default() -> Self {
        Counts::Shared([0; 6])
    }
}

/// The accumulators of an image: every pixel's [`PixelAccum`], and the [`BLOCKS`] blocks of
/// every pixel stored block-major (block g of all pixels together, a plane). Iteration i
/// writes plane i mod BLOCKS only, so a run of fewer iterations than BLOCKS never touches
/// the planes it has not reached (zeroed memory: pages cost nothing until written), and a
/// pass that reads only the accumulators reads 392 bytes a pixel, not 1096.
///
/// A plane keeps the sums of every pixel (44 bytes each, [`BlockSums`]) and its counts once
/// for all pixels while they agree, which in a render is always but for an NB map that puts
/// NB = 1 beside larger NB (their F and L^2 counts differ) or an interrupted iteration: then
/// the plane takes each pixel's own counts (24 bytes more a pixel), exactly as they were.
#[derive(Clone, Debug, Default)]
pub struct Accum {
    pixels: Vec<PixelAccum>,
    planes: Vec<BlockSums>,
    counts: [Counts; BLOCKS],
    /// The planes written so far (the others are still zero, and untouched).
    written: [bool; BLOCKS],
    /// The counts each pixel's block received in the iteration being written into a plane
    /// of shared counts (`block::kind_of`; 0: not written), until [`Accum::finish`].
    kinds: Vec<u8>,
    /// That plane.
    pending: Option<usize>,
    /// Merges in progress over planes of shared counts (`Accum::merge`).
    passes: [Option<Pass>; BLOCKS],
}

/// A merge in progress over a plane of shared counts: every pixel merged so far, in order
/// from pixel 0, received the same counts `add`, which the shared counts take up once the
/// last pixel is merged. Until then the merged pixels' sums hold them and their counts do
/// not: `compact` (or any write) ends an unfinished pass, giving those pixels their own.
#[derive(Clone, Copy, Debug)]
struct Pass {
    add: [u32; 6],
    next: usize,
}

/// One row of pixels and their blocks in the plane an iteration writes (`Accum::rows_mut`).
pub struct Row<'a> {
    pixels: &'a mut [PixelAccum],
    sums: &'a mut [BlockSums],
    counts: RowCounts<'a>,
}

enum RowCounts<'a> {
    Own(&'a mut [[u32; 6]]),
    Shared { meas: u32, kinds: &'a mut [u8] },
}

impl Row<'_> {
    /// Pixel x of the row and its block, to be written.
    #[inline(always)]
    pub fn pixel(&mut self, x: usize) -> (&mut PixelAccum, BlockMut<'_>) {
        let sums = &mut self.sums[x];
        let b = match &mut self.counts {
            RowCounts::Own(n) => BlockMut::Own(sums, &mut n[x]),
            RowCounts::Shared { meas, kinds } => BlockMut::Shared {
                sums,
                meas: *meas,
                kind: &mut kinds[x],
            },
        };
        (&mut self.pixels[x], b)
    }

    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }
}

impl Accum {
    /// `n` empty pixels, from zeroed memory (`arch::zeroed_vec`): the allocator hands a
    /// large zeroed buffer over as untouched pages that the kernel zeroes at their first
    /// write, in the render threads, rather than as a pass over hundreds of megabytes before
    /// the first iteration. (Empty is all zero bits: every field is a count, a sum or a
    /// zero-padded tail list.)
    pub fn new(n: usize) -> Accum {
        Accum::try_new(n).unwrap_or_else(|e| panic!("{e:#}"))
    }

    /// `new`, failing with a message where the memory has no room for the accumulators.
    pub fn try_new(n: usize) -> anyhow::Result<Accum> {
        Ok(Accum {
            pixels: crate::arch::try_zeroed_vec(n, "the per-pixel accumulators")?,
            planes: crate::arch::try_zeroed_vec(
                n.saturating_mul(BLOCKS),
                "the per-pixel iteration blocks",
            )?,
            counts: Default::default(),
            written: [false; BLOCKS],
            kinds: crate::arch::try_zeroed_vec(n, "the per-pixel iteration kinds")?,
            pending: None,
            passes: [None; BLOCKS],
        })
    }

    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// Whether plane `g` has been written (an unwritten one holds only zeros).
    pub fn written(&self, g: usize) -> bool {
        self.written[g]
    }

    /// How many of the BLOCKS planes have been written.
    pub fn planes_written(&self) -> usize {
        self.written.iter().filter(|&&w| w).count()
    }

    /// How many planes hold each pixel's own counts.
    pub fn planes_with_own_counts(&self) -> usize {
        self.counts
            .iter()
            .filter(|c| matches!(c, Counts::Own(_)))
            .count()
    }

    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Pixel `p` with its blocks.
    #[inline]
    pub fn pixel(&self, p: usize) -> Pixel<'_> {
        debug_assert!(self.pending.is_none(), "an iteration not finished");
        Pixel {
            core: &self.pixels[p],
            src: Src::Image(self, p),
        }
    }

    /// The counts of pixel `p`'s block `g`.
    #[inline(always)]
    pub(super) fn counts(&self, p: usize, g: usize) -> [u32; 6] {
        match &self.counts[g] {
            Counts::Shared(c) => *c,
            Counts::Own(v) => v[p],
        }
    }

    /// Pixel `p`'s block `g`.
    #[inline(always)]
    pub(super) fn block(&self, p: usize, g: usize) -> Block {
        Block::from_parts(self.counts(p, g), &self.planes[g * self.len() + p])
    }

    /// Every pixel in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Pixel<'_>> + '_ {
        (0..self.len()).map(move |p| self.pixel(p))
    }

    /// Every pixel, in parallel (collected in order).
    pub fn par_iter(&self) -> impl rayon::iter::IndexedParallelIterator<Item = Pixel<'_>> + '_ {
        (0..self.len()).into_par_iter().map(move |p| self.pixel(p))
    }

    /// The plane of iteration `iteration`, marked written.
    fn write_plane(&mut self, iteration: u64) -> usize {
        let g = block_of(iteration);
        self.written[g] = true;
        g
    }

    /// Give plane `g` each pixel's own counts (the shared ones, copied).
    fn own(&mut self, g: usize) -> &mut Vec<[u32; 6]> {
        if let Counts::Shared(c) = self.counts[g] {
            self.counts[g] = Counts::Own(vec![c; self.len()]);
        }
        match &mut self.counts[g] {
            Counts::Own(v) => v,
            Counts::Shared(_) => unreachable!("made own just above"),
        }
    }

    /// End plane `g`'s merge pass: the pixels it merged received its counts, which the
    /// shared counts take up where every pixel was merged, and those pixels alone otherwise
    /// (each then holds its own).
    fn end_pass(&mut self, g: usize) {
        let (Some(pass), Counts::Shared(c)) = (self.passes[g].take(), &self.counts[g]) else {
            return;
        };
        let mut merged = *c;
        for (m, a) in merged.iter_mut().zip(pass.add) {
            // The pixels' block merges checked this sum.
            *m += a;
        }
        if pass.next == self.len() {
            self.counts[g] = Counts::Shared(merged);
        } else {
            let v = self.own(g);
            v[..pass.next].iter_mut().for_each(|n| *n = merged);
        }
    }

    /// End every plane's unfinished merge pass.
    fn end_passes(&mut self) {
        for g in 0..BLOCKS {
            self.end_pass(g);
        }
    }

    /// Pixel `p` and its block of iteration `iteration`, to be written on its own (the
    /// plane takes each pixel's own counts: one pixel is written, not all).
    fn slot(&mut self, p: usize, iteration: u64) -> (&mut PixelAccum, BlockMut<'_>) {
        self.end_passes();
        let g = self.write_plane(iteration);
        let n = self.len();
        self.own(g);
        let Counts::Own(v) = &mut self.counts[g] else {
            unreachable!("made own just above")
        };
        (
            &mut self.pixels[p],
            BlockMut::Own(&mut self.planes[g * n + p], &mut v[p]),
        )
    }

    /// Add iteration `iteration`'s estimates to pixel `p`.
    pub fn add(&mut self, p: usize, iteration: u64, rgb: [f64; 3], e: &IterEstimates) {
        let (a, b) = self.slot(p, iteration);
        a.add(b, rgb, e);
    }

    /// Add iteration `iteration`'s image and nested-radius differences to pixel `p`.
    pub fn add_image(&mut self, p: usize, iteration: u64, rgb: [f64; 3], s: f64, d: [f64; 2]) {
        let (a, b) = self.slot(p, iteration);
        a.add_image(b, rgb, s, d);
    }

    /// Add iteration `iteration`'s image only to pixel `p`.
    pub fn add_image_only(&mut self, p: usize, iteration: u64, rgb: [f64; 3], s: f64) {
        let (a, b) = self.slot(p, iteration);
        a.add_image_only(b, rgb, s);
    }

    /// The pixels in rows of `width`, each with its blocks in iteration `iteration`'s plane,
    /// in parallel: how an iteration writes its results. [`Accum::finish`] must follow
    /// before the accumulators are read.
    pub fn rows_mut(
        &mut self,
        width: usize,
        iteration: u64,
    ) -> impl rayon::iter::IndexedParallelIterator<Item = Row<'_>> + '_ {
        use rayon::iter::Either;
        self.end_passes();
        let (g, n) = (self.write_plane(iteration), self.len());
        let rows = self
            .pixels
            .par_chunks_mut(width)
            .zip(self.planes[g * n..(g + 1) * n].par_chunks_mut(width));
        match &mut self.counts[g] {
            Counts::Own(v) => Either::Left(rows.zip(v.par_chunks_mut(width)).map(
                |((pixels, sums), n)| Row {
                    pixels,
                    sums,
                    counts: RowCounts::Own(n),
                },
            )),
            Counts::Shared(c) => {
                self.pending = Some(g);
                let meas = c[count::MEAS];
                Either::Right(rows.zip(self.kinds.par_chunks_mut(width)).map(
                    move |((pixels, sums), kinds)| Row {
                        pixels,
                        sums,
                        counts: RowCounts::Shared { meas, kinds },
                    },
                ))
            }
        }
    }

    /// End the iteration `rows_mut` wrote: a plane of shared counts takes the counts its
    /// pixels received, once, where all received the same; otherwise each pixel keeps its
    /// own (the shared ones plus what it received).
    pub fn finish(&mut self) {
        let Some(g) = self.pending.take() else {
            return;
        };
        let k0 = self.kinds.first().copied().unwrap_or(0);
        let same = self.kinds.par_iter().all(|&k| k == k0);
        if same {
            // Every pixel received the same counts (none, where a signal came before the
            // first row).
            if let Counts::Shared(c) = &mut self.counts[g] {
                add_kind(c, k0);
            }
        } else {
            let kinds = std::mem::take(&mut self.kinds);
            let v = self.own(g);
            v.par_iter_mut()
                .zip(&kinds)
                .for_each(|(n, &k)| add_kind(n, k));
            self.kinds = kinds;
        }
        self.kinds.par_iter_mut().for_each(|k| *k = 0);
    }

    /// Planes whose pixels all hold the same counts share them again (after records were
    /// set or merged pixel by pixel).
    pub fn compact(&mut self) {
        self.end_passes();
        for c in self.counts.iter_mut() {
            if let Counts::Own(v) = c {
                if let Some(&first) = v.first() {
                    if v.par_iter().all(|n| *n == first) {
                        *c = Counts::Shared(first);
                    }
                }
            }
        }
    }

    /// Overwrite pixel `p` with a record (`compact` once all are set).
    pub fn set(&mut self, p: usize, r: &PixelRecord) {
        self.end_passes();
        let n = self.len();
        self.pixels[p] = r.core;
        for (g, b) in r.blocks.iter().enumerate() {
            // An empty block over an unwritten plane is already there: leave its page alone.
            self.written[g] |= !b.is_empty();
            if self.written[g] {
                if !matches!(self.counts[g], Counts::Shared(c) if c == b.n) {
                    self.own(g)[p] = b.n;
                }
                self.planes[g * n + p] = b.sums_part();
            }
        }
    }

    /// Add another accumulator of pixel `p`, filled by other iterations (a shard of the
    /// same render): sums and counts add block by block, the tails keep the largest of both.
    /// Blocks that only one side filled come out bit for bit as that side's. False (and the
    /// pixel partly merged) where a block's count would overflow. (`compact` once all are
    /// merged, before the counts are read.)
    ///
    /// A shard merged pixel by pixel in order, every pixel with the same counts in a block
    /// (as every render's shard is), leaves that plane's counts shared (`Pass`); otherwise
    /// the plane takes each pixel's own.
    #[must_use]
    pub fn merge(&mut self, p: usize, o: &PixelRecord) -> bool {
        let n = self.len();
        let a = &mut self.pixels[p];
        for k in 0..3 {
            a.rgb[k] += o.core.rgb[k];
        }
        a.total.add(&o.core.total);
        let (t, u) = (&mut a.tails, &o.core.tails);
        for (x, y) in t.tops_mut().into_iter().zip(u.tops()) {
            x.merge(y);
        }
        t.camera_draws = t.camera_draws.saturating_add(u.camera_draws);
        t.pair_draws = t.pair_draws.saturating_add(u.pair_draws);
        t.s_draws = t.s_draws.saturating_add(u.s_draws);
        for (g, ob) in o.blocks.iter().enumerate() {
            if let Counts::Shared(c) = self.counts[g] {
                let fits = match self.passes[g] {
                    None => p == 0,
                    Some(pass) => pass.next == p && pass.add == ob.n,
                };
                if fits {
                    if !ob.is_empty() {
                        self.written[g] = true;
                        let mut b = Block::from_parts(c, &self.planes[g * n + p]);
                        if !b.merge(ob) {
                            return false;
                        }
                        self.planes[g * n + p] = b.sums_part();
                    }
                    self.passes[g] = Some(Pass {
                        add: ob.n,
                        next: p + 1,
                    });
                    if p + 1 == n {
                        self.end_pass(g);
                    }
                    continue;
                }
                self.end_pass(g);
            }
            if ob.is_empty() {
                continue;
            }
            self.written[g] = true;
            let mut b = self.block(p, g);
            if !b.merge(ob) {
                return false;
            }
            self.own(g)[p] = b.n;
            self.planes[g * n + p] = b.sums_part();
        }
        true
    }

    /// Forget what depends on the counts: the measured variance. The tails are kept: each
    /// draw is an unbiased estimate of a count-independent moment, and draws taken at other
    /// counts differ in spread, not in tail shape (a scale mixture has its parts' shape).
    /// `suggest`'s pilot changes the counts every iteration.
    pub fn restart_measured(&mut self) {
        self.end_passes();
        let n = self.len();
        for g in (0..BLOCKS).filter(|&g| self.written[g]) {
            match &mut self.counts[g] {
                Counts::Shared(c) => c[count::MEAS] = 0,
                Counts::Own(v) => v.iter_mut().for_each(|c| c[count::MEAS] = 0),
            }
            self.planes[g * n..(g + 1) * n]
                .iter_mut()
                .for_each(restart_sums);
        }
        self.pixels.iter_mut().for_each(restart_total);
    }
}

impl std::ops::Index<usize> for Accum {
    type Output = PixelAccum;
    fn index(&self, p: usize) -> &PixelAccum {
        &self.pixels[p]
    }
}

#[cfg(test)]
mod tests;
