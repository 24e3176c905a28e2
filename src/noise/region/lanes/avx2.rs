use super::Coefs;
use std::arch::x86_64::*;

/// Quantities of the replicates 0..4k (k as many whole groups of four as there are),
/// written to `q`; returns 4k. Operation for operation the scalar loop of
/// `Lanes::add_any`: each `if` there is a mask here (`and` where the other side is 0,
/// a blend where it is a value), and `max(0.0)` keeps the value where it is greater
/// than 0 and gives 0 otherwise (NaN included), as `f64::max` does (both zeros add to
/// the same sum).
///
/// Safety: only on a processor that has AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn quantities(
    x: [&[f64]; 7],
    inv: [&[f64]; 8],
    masks: &[Vec<f64>; 4],
    k3: &Coefs,
    q: [&mut [f64]; 6],
) -> usize {
    let n = x[0].len();
    let whole = n / 4 * 4;
    // Macros, not closures: a closure would not inherit this function's target feature,
    // and would be called with its vectors passed through memory.
    macro_rules! ld {
        ($s:expr, $r:expr) => {{
            let s: &[f64] = &$s[$r..$r + 4];
            // SAFETY: `s` holds four f64 (an unaligned load reads exactly those).
            unsafe { _mm256_loadu_pd(s.as_ptr()) }
        }};
    }
    macro_rules! st {
        ($d:expr, $r:expr, $v:expr) => {{
            let d: &mut [f64] = &mut $d[$r..$r + 4];
            // SAFETY: `d` holds four f64 (an unaligned store writes exactly those).
            unsafe { _mm256_storeu_pd(d.as_mut_ptr(), $v) }
        }};
    }
    let all = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
    let zero = _mm256_setzero_pd();
    let no_camera = if k3.no_camera { all } else { zero };
    let no_light = if k3.no_light { all } else { zero };
    let (c0, c1, c2) = (
        _mm256_set1_pd(k3.c[0]),
        _mm256_set1_pd(k3.c[1]),
        _mm256_set1_pd(k3.c[2]),
    );
    let one = _mm256_set1_pd(1.0);
    let [xs, xcm, xl2, xb, xf, xsm, xs2m] = x;
    let [inv_all, inv_meas, inv_meas1, inv_l2, inv_est, inv_b, inv_f, floor2] = inv;
    let [m_l2, m_var, m_b, m_f] = masks;
    let [q0, q1, q2, q3, q4, q5] = q;
    let mut r = 0;
    while r < whole {
        let inv_all_r = ld!(inv_all, r);
        let l = _mm256_mul_pd(ld!(xs, r), inv_all_r);
        let w = _mm256_div_pd(one, _mm256_add_pd(_mm256_mul_pd(l, l), ld!(floor2, r)));
        let xsm_r = ld!(xsm, r);
        let d = _mm256_sub_pd(
            ld!(xs2m, r),
            _mm256_mul_pd(_mm256_mul_pd(xsm_r, xsm_r), ld!(inv_meas, r)),
        );
        let v = _mm256_mul_pd(d, ld!(inv_meas1, r));
        let v = _mm256_and_pd(v, _mm256_cmp_pd::<_CMP_GT_OQ>(v, zero));
        let m_var_r = ld!(m_var, r);
        let var = _mm256_and_pd(v, m_var_r);
        let l2 = _mm256_blendv_pd(
            _mm256_sub_pd(_mm256_mul_pd(l, l), _mm256_mul_pd(var, inv_all_r)),
            _mm256_mul_pd(ld!(xl2, r), ld!(inv_l2, r)),
            ld!(m_l2, r),
        );
        let cm = _mm256_mul_pd(ld!(xcm, r), ld!(inv_est, r));
        let inter = _mm256_mul_pd(_mm256_sub_pd(cm, l2), c0);
        let camera = _mm256_andnot_pd(
            no_camera,
            _mm256_mul_pd(
                c1,
                _mm256_sub_pd(_mm256_mul_pd(ld!(xb, r), ld!(inv_b, r)), l2),
            ),
        );
        let light = _mm256_andnot_pd(
            no_light,
            _mm256_mul_pd(
                c2,
                _mm256_sub_pd(_mm256_mul_pd(ld!(xf, r), ld!(inv_f, r)), l2),
            ),
        );
        let terms = _mm256_and_pd(
            _mm256_or_pd(no_camera, ld!(m_b, r)),
            _mm256_or_pd(no_light, ld!(m_f, r)),
        );
        let total = _mm256_add_pd(_mm256_add_pd(inter, camera), light);
        st!(q0, r, l);
        st!(q1, r, _mm256_and_pd(_mm256_mul_pd(inter, w), terms));
        st!(q2, r, _mm256_and_pd(_mm256_mul_pd(camera, w), terms));
        st!(q3, r, _mm256_and_pd(_mm256_mul_pd(light, w), terms));
        st!(q4, r, _mm256_and_pd(_mm256_mul_pd(total, w), terms));
        st!(q5, r, _mm256_and_pd(_mm256_mul_pd(v, w), m_var_r));
        r += 4;
    }
    whole
}
