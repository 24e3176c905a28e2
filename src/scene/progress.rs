//! What scene loading is doing now, for whoever shows progress (the command line's spinner,
//! the viewer's status bar): a large mesh takes seconds to read, check and build a tree over.

use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};

/// A phase of loading.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Phase {
    Idle = 0,
    Reading = 1,
    Parsing = 2,
    Faces = 3,
    Tree = 4,
}

static PHASE: AtomicU8 = AtomicU8::new(0);
/// Triangles in the scene being built (0 until known).
static TRIANGLES: AtomicU64 = AtomicU64::new(0);

/// Enter a phase (`Idle` when loading ends).
pub fn set(p: Phase) {
    PHASE.store(p as u8, Ordering::Relaxed);
}

/// The triangles of the scene being built, once known.
pub fn set_triangles(n: usize) {
    TRIANGLES.store(n as u64, Ordering::Relaxed);
}

/// What loading is doing, in words; None when nothing loads.
pub fn current() -> Option<String> {
    let n = TRIANGLES.load(Ordering::Relaxed);
    let tris = if n > 0 {
        format!(" ({:.2} M triangles)", n as f64 / 1e6)
    } else {
        String::new()
    };
    match PHASE.load(Ordering::Relaxed) {
        1 => Some("reading the files".into()),
        2 => Some("parsing the mesh".into()),
        3 => Some(format!("checking the faces{tris}")),
        4 => Some(format!("building the ray-tracing tree{tris}")),
        _ => None,
    }
}

/// A phase entered for as long as the guard lives: dropped, it puts back the phase (and the
/// triangle count) it found. `Scene::from_parts` runs inside a file's load and alone (a scene
/// built in code, the viewer's default); alone, a phase merely set would stay set, and the
/// viewer's status bar would say "loading" for good. A guard restores only while the phase
/// is still the one it set (another load on another thread may have moved it since).
pub struct Stage {
    phase: u8,
    triangles: u64,
    set: u8,
}

/// Enter `p` until the returned guard is dropped.
pub fn enter(p: Phase) -> Stage {
    let stage = Stage {
        phase: PHASE.load(Ordering::Relaxed),
        triangles: TRIANGLES.load(Ordering::Relaxed),
        set: p as u8,
    };
    set(p);
    stage
}

impl Drop for Stage {
    fn drop(&mut self) {
        // From the phase this guard entered, or one entered after it and left (`set` may
        // have moved it on: from_parts goes from the faces to the tree).
        let now = PHASE.load(Ordering::Relaxed);
        if now >= self.set {
            PHASE.store(self.phase, Ordering::Relaxed);
            TRIANGLES.store(self.triangles, Ordering::Relaxed);
        }
    }
}

/// Sets `Idle` when dropped: loading ends however it ends.
pub struct Loading;

impl Loading {
    pub fn start() -> Loading {
        set_triangles(0);
        set(Phase::Reading);
        Loading
    }
}

impl Drop for Loading {
    fn drop(&mut self) {
        set(Phase::Idle);
        set_triangles(0);
    }
}
