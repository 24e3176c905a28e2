//! The photon map: a hash grid with cells 2r wide, built by counting sort, queried over
//! the 2x2x2 cells that a sphere of radius r can touch (as SmallVCM's hashgrid does, but
//! visiting each hash bucket once, so a bucket two cells share is not counted twice).

use crate::light_paths::{LightPaths, Photon};
use glam::Vec3;

pub struct PhotonMap {
    inv_cell: f32,
    radius: f32,
    r2: f32,
    mask: u32,
    /// Bucket b holds photons[starts[b]..starts[b + 1]].
    starts: Vec<u32>,
    /// One bit per bucket: occupied. Small enough for the cache, it spares the query the
    /// memory read of an empty bucket (most of the 8 for photons on a wall).
    occupied: Vec<u64>,
    /// Positions alone, 16-byte aligned, for the distance test (the hot loop of merging).
    pos: Vec<glam::Vec4>,
    pub photons: Vec<Photon>,
    pub mis: Vec<f32>,
    pub stride: usize,
}

#[inline]
fn hash(x: i32, y: i32, z: i32) -> u32 {
    (x as u32).wrapping_mul(73_856_093)
        ^ (y as u32).wrapping_mul(19_349_663)
        ^ (z as u32).wrapping_mul(83_492_791)
}

impl PhotonMap {
    pub fn build(paths: LightPaths, radius: f32) -> PhotonMap {
        let n = paths.photons.len();
        let size = n.max(1).next_power_of_two() as u32;
        let mask = size - 1;
        let inv_cell = 1.0 / (2.0 * radius);
        let cell_of = |p: Vec3| {
            let c = (p * inv_cell).floor();
            hash(c.x as i32, c.y as i32, c.z as i32) & mask
        };
        let buckets: Vec<u32> = paths.photons.iter().map(|p| cell_of(p.pos)).collect();
        let mut starts = vec![0u32; size as usize + 1];
        for &b in &buckets {
            starts[b as usize + 1] += 1;
        }
        for i in 0..size as usize {
            starts[i + 1] += starts[i];
        }
        let mut occupied = vec![0u64; (size as usize).div_ceil(64)];
        for &b in &buckets {
            occupied[(b >> 6) as usize] |= 1u64 << (b & 63);
        }
        let mut fill = starts.clone();
        let stride = paths.stride;
        let mut order = vec![0u32; n];
        for (i, &b) in buckets.iter().enumerate() {
            order[fill[b as usize] as usize] = i as u32;
            fill[b as usize] += 1;
        }
        let photons: Vec<Photon> = order.iter().map(|&i| paths.photons[i as usize]).collect();
        let pos = photons
            .iter()
            .map(|p| p.pos.extend(f32::from_bits(p.segments)))
            .collect();
        let mut mis = Vec::with_capacity(n * stride);
        if stride > 0 {
            for &i in &order {
                let i = i as usize;
                mis.extend_from_slice(&paths.mis[i * stride..(i + 1) * stride]);
            }
        }
        PhotonMap {
            inv_cell,
            radius,
            r2: radius * radius,
            mask,
            starts,
            occupied,
            pos,
            photons,
            mis,
            stride,
        }
    }

    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// Call `f(photon, mis partial sums)` for every photon within r of `p` whose light path
    /// has at most `budget` segments. Returns the number of photons found.
    #[inline]
    pub fn query(&self, p: Vec3, budget: u32, mut f: impl FnMut(&Photon, &[f32])) -> u32 {
        if self.photons.is_empty() {
            return 0;
        }
        let lo = ((p - Vec3::splat(self.radius)) * self.inv_cell).floor();
        let (x0, y0, z0) = (lo.x as i32, lo.y as i32, lo.z as i32);
        // First the (independent) bucket ranges, so their memory reads overlap; then the scans.
        let mut seen = [u32::MAX; 8];
        let mut ranges = [(0usize, 0usize); 8];
        let mut nseen = 0;
        for dz in 0..2 {
            for dy in 0..2 {
                for dx in 0..2 {
                    let b = hash(x0 + dx, y0 + dy, z0 + dz) & self.mask;
                    if self.occupied[(b >> 6) as usize] & (1u64 << (b & 63)) == 0
                        || seen[..nseen].contains(&b)
                    {
                        continue;
                    }
                    seen[nseen] = b;
                    ranges[nseen] = (
                        self.starts[b as usize] as usize,
                        self.starts[b as usize + 1] as usize,
                    );
                    nseen += 1;
                }
            }
        }
        let mut found = 0;
        for &(s, e) in &ranges[..nseen] {
            for (k, q) in self.pos[s..e].iter().enumerate() {
                if (q.truncate() - p).length_squared() <= self.r2 && q.w.to_bits() <= budget {
                    let k = s + k;
                    found += 1;
                    f(
                        &self.photons[k],
                        &self.mis[k * self.stride..(k + 1) * self.stride],
                    );
                }
            }
        }
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Purpose, Rng};

    #[test]
    fn query_finds_exactly_the_photons_within_the_radius() {
        let mut rng = Rng::new(9, 0, Purpose::LightPath, 0);
        let photons: Vec<Photon> = (0..5000)
            .map(|i| Photon {
                pos: Vec3::new(rng.uniform(), rng.uniform(), rng.uniform() * 0.1),
                path: i,
                wi: Vec3::Z,
                segments: 1,
                power: Vec3::ONE,
            })
            .collect();
        let brute = photons.clone();
        let map = PhotonMap::build(
            LightPaths {
                photons,
                mis: Vec::new(),
                stride: 0,
                paths: 5000,
            },
            0.03,
        );
        for _ in 0..500 {
            let q = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform() * 0.1);
            let mut got: Vec<u32> = Vec::new();
            map.query(q, u32::MAX, |ph, _| got.push(ph.path));
            got.sort();
            let mut want: Vec<u32> = brute
                .iter()
                .filter(|p| (p.pos - q).length_squared() <= 0.03 * 0.03)
                .map(|p| p.path)
                .collect();
            want.sort();
            assert_eq!(got, want);
        }
    }
}
