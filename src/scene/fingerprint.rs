//! A scene's fingerprint: a hash of what it renders (FNV-1a over its triangles' bits and the
//! printed form of its materials, lights and camera), the same on every platform and run of
//! one version of bdpm; a version that changes those types' printed form changes it too.

use super::Scene;

/// FNV-1a, 64 bit: the same hash on every platform.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn u32(&mut self, x: u32) {
        self.bytes(&x.to_le_bytes());
    }
    fn f32(&mut self, x: f32) {
        self.u32(x.to_bits());
    }
}

impl Scene {
    /// The fingerprint of what the scene renders: triangles, their materials and emission,
    /// the lights and the camera (its name aside). Shards and NB maps carry it: a copy of the
    /// scene elsewhere is the same scene, an edited file at the same path is not.
    pub fn fingerprint(&self) -> u64 {
        let scene = self;
        let mut h = Fnv::new();
        for (k, t) in scene.tri_vertices.iter().enumerate() {
            t.iter().flat_map(|v| v.to_array()).for_each(|x| h.f32(x));
            h.u32(scene.tri_material[k]);
            scene.tri_emission[k]
                .to_array()
                .iter()
                .for_each(|&x| h.f32(x));
            if let Some(n) = &scene.tri_normals[k] {
                n.iter().flat_map(|v| v.to_array()).for_each(|x| h.f32(x));
            }
        }
        h.bytes(format!("{:?}", scene.materials).as_bytes());
        h.bytes(format!("{:?}", scene.lights).as_bytes());
        h.bytes(format!("{:?}", scene.camera).as_bytes());
        h.0
    }
}
