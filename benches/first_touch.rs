//! What fresh memory costs on this machine: 400 MiB taken from the system, touched page by
//! page (a byte every 4 KiB: each first write faults in a zeroed page), then written once
//! more (memset speed, the pages in place), as plain pages (4 KiB where transparent huge pages
//! are `madvise`, the usual setting) and advised to be huge (`arch::zeroed_vec`).
//! `cargo bench --bench first_touch` prints both, in s and GB/s, for 3 rounds. A round's
//! memory goes back to the system before the next; the first round's is what a new process
//! meets, and a later round may take again what the round before freed.

use std::time::Instant;

fn touch(v: &mut [u8]) -> (f64, f64) {
    let t = Instant::now();
    for i in (0..v.len()).step_by(4096) {
        v[i] = 1;
    }
    std::hint::black_box(&mut *v);
    let first = t.elapsed().as_secs_f64();
    let t = Instant::now();
    v.fill(2);
    std::hint::black_box(&v[v.len() / 2]);
    (first, t.elapsed().as_secs_f64())
}

fn main() {
    const N: usize = 400 << 20;
    let gb = |s: f64| N as f64 / s / 1e9; // GB/s, 10^9 bytes
    for round in 1..=3 {
        for huge in [false, true] {
            let mut v: Vec<u8> = if huge {
                bdpm::arch::zeroed_vec(N)
            } else {
                vec![0u8; N]
            };
            let (first, again) = touch(&mut v);
            println!(
                "round {round}, {}: first touch {first:.3} s ({:.1} GB/s), written again {again:.3} s ({:.1} GB/s)",
                if huge { "huge pages advised" } else { "4 KiB pages      " },
                gb(first),
                gb(again)
            );
        }
    }
}
