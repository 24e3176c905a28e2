//! The image's accumulators: every pixel's totals and its interleaved iteration blocks,
//! stored plane by plane.

use super::*;

/// The accumulators of an image: every pixel's [`PixelAccum`], and the [`BLOCKS`] blocks of
/// every pixel stored block-major (block g of all pixels together, a plane). Iteration i
/// writes plane i mod BLOCKS only, so a run of fewer iterations than BLOCKS never touches
/// the planes it has not reached (zeroed memory: pages cost nothing until written), and a
/// pass that reads only the accumulators reads 392 bytes a pixel, not 1480.
#[derive(Clone, Debug, Default)]
pub struct Accum {
    pixels: Vec<PixelAccum>,
    planes: Vec<Block>,
    /// The planes written so far (the others are still zero, and untouched).
    written: [bool; BLOCKS],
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
            written: [false; BLOCKS],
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

    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Pixel `p` with its blocks.
    #[inline]
    pub fn pixel(&self, p: usize) -> Pixel<'_> {
        Pixel {
            core: &self.pixels[p],
            base: &self.planes[p..],
            stride: self.pixels.len(),
        }
    }

    /// Every pixel in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Pixel<'_>> + '_ {
        (0..self.len()).map(move |p| self.pixel(p))
    }

    /// Every pixel, in parallel (collected in order).
    pub fn par_iter(&self) -> impl rayon::iter::IndexedParallelIterator<Item = Pixel<'_>> + '_ {
        use rayon::prelude::*;
        (0..self.len()).into_par_iter().map(move |p| self.pixel(p))
    }

    /// The plane of iteration `iteration`, marked written: where its blocks start.
    fn write_plane(&mut self, iteration: u64) -> usize {
        let g = block_of(iteration);
        self.written[g] = true;
        g * self.len()
    }

    /// Pixel `p` and its block of iteration `iteration`, to be written.
    fn slot(&mut self, p: usize, iteration: u64) -> (&mut PixelAccum, &mut Block) {
        let start = self.write_plane(iteration);
        (&mut self.pixels[p], &mut self.planes[start + p])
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

    /// The pixels in rows of `width`, each with the same row of iteration `iteration`'s
    /// plane, in parallel: how an iteration writes its results.
    pub fn rows_mut(
        &mut self,
        width: usize,
        iteration: u64,
    ) -> impl rayon::iter::IndexedParallelIterator<Item = (&mut [PixelAccum], &mut [Block])> + '_
    {
        use rayon::prelude::*;
        let (start, n) = (self.write_plane(iteration), self.len());
        self.pixels
            .par_chunks_mut(width)
            .zip(self.planes[start..start + n].par_chunks_mut(width))
    }

    /// Overwrite pixel `p` with a record.
    pub fn set(&mut self, p: usize, r: &PixelRecord) {
        let n = self.len();
        self.pixels[p] = r.core;
        for (g, b) in r.blocks.iter().enumerate() {
            // An empty block over an unwritten plane is already there: leave its page alone.
            self.written[g] |= !b.is_empty();
            if self.written[g] {
                self.planes[g * n + p] = *b;
            }
        }
    }

    /// Add another accumulator of pixel `p`, filled by other iterations (a shard of the
    /// same render): sums and counts add block by block, the tails keep the largest of both.
    /// Blocks that only one side filled come out bit for bit as that side's. False (and the
    /// pixel partly merged) where a block's count would overflow.
    #[must_use]
    pub fn merge(&mut self, p: usize, o: &PixelRecord) -> bool {
        let n = self.len();
        let a = &mut self.pixels[p];
        for k in 0..3 {
            a.rgb[k] += o.core.rgb[k];
        }
        a.total.add(&o.core.total);
        for (g, ob) in o.blocks.iter().enumerate() {
            if ob.is_empty() {
                continue;
            }
            self.written[g] = true;
            if !self.planes[g * n + p].merge(ob) {
                return false;
            }
        }
        let (t, u) = (&mut a.tails, &o.core.tails);
        for (x, y) in t.tops_mut().into_iter().zip(u.tops()) {
            x.merge(y);
        }
        t.camera_draws = t.camera_draws.saturating_add(u.camera_draws);
        t.pair_draws = t.pair_draws.saturating_add(u.pair_draws);
        t.s_draws = t.s_draws.saturating_add(u.s_draws);
        true
    }

    /// Forget what depends on the counts: the measured variance. The tails are kept: each
    /// draw is an unbiased estimate of a count-independent moment, and draws taken at other
    /// counts differ in spread, not in tail shape (a scale mixture has its parts' shape).
    /// `suggest`'s pilot changes the counts every iteration.
    pub fn restart_measured(&mut self) {
        let n = self.len();
        for g in (0..BLOCKS).filter(|&g| self.written[g]) {
            self.planes[g * n..(g + 1) * n]
                .iter_mut()
                .for_each(restart_block);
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
