//! The dense kernels on both paths (portable, and AVX2 + FMA where the CPU has it), each
//! called explicitly: against a plain f64 sum within the rounding bound of a sum of that many
//! terms; against their documented summation order bit for bit (separate multiply and add on
//! the portable path, one fused multiply-add on the native path); and the two paths against
//! each other. The path switch (`SLABTRACK_KERNELS`) is parsed here; the paper baseline on
//! each forced path is `tests/golden.rs`.

use slabtrack::numerics::kernels::{Kernels, KERNELS_ENV, SLAB_CHUNK};

/// Values of order one with no pattern the kernels could exploit.
fn data(n: usize, seed: f64) -> Vec<f64> {
    (0..n).map(|i| ((i as f64 + seed) * 0.731).sin()).collect()
}

fn lanes(n: usize, seed: f64) -> Vec<[f64; 4]> {
    let flat = data(4 * n, seed);
    flat.chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect()
}

/// The multiply-add `a b + c` of a path: rounded twice on the portable path (the product,
/// then the sum), once on the native path.
fn madd(k: Kernels) -> fn(f64, f64, f64) -> f64 {
    if k == Kernels::PORTABLE {
        |a, b, c| a * b + c
    } else {
        f64::mul_add
    }
}

/// Largest difference between two evaluations of a sum of `n` terms of absolute sum `abs`,
/// each in some order with every product and sum rounded: each lies within
/// `γ_n abs` of the exact sum, `γ_n = n u / (1 − n u)`, `u = 2⁻⁵³` (Higham, Accuracy and
/// Stability of Numerical Algorithms, §3.1), so they differ by at most `2 γ_n abs`.
fn bound(n: usize, abs: f64) -> f64 {
    let nu = n as f64 * f64::EPSILON / 2.0;
    2.0 * nu / (1.0 - nu) * abs
}

/// Every path this CPU can run (the native one is skipped, with a note, where it cannot).
fn paths() -> Vec<Kernels> {
    let all = Kernels::available();
    if all.len() == 1 {
        eprintln!("note: this CPU lacks AVX2 or FMA; only the portable kernels are tested");
    }
    all
}

/// The documented order of `Kernels::dot`, written from its doc comment with indices.
fn dot_in_order(a: &[f64], b: &[f64], madd: fn(f64, f64, f64) -> f64) -> f64 {
    let n = a.len().min(b.len());
    let mut acc = [0.0f64; 16];
    let full16 = n / 16 * 16;
    for j in 0..full16 {
        acc[j % 16] = madd(a[j], b[j], acc[j % 16]);
    }
    let full4 = full16 + (n - full16) / 4 * 4;
    for j in full16..full4 {
        acc[(j - full16) % 4] = madd(a[j], b[j], acc[(j - full16) % 4]);
    }
    let lane = |l: usize| (acc[l] + acc[l + 4]) + (acc[l + 8] + acc[l + 12]);
    let mut s = (lane(0) + lane(1)) + (lane(2) + lane(3));
    for j in full4..n {
        s = madd(a[j], b[j], s);
    }
    s
}

/// Every length from 0 to 70 (the 16- and 4-blocks and every tail), unequal lengths too.
#[test]
fn dot_on_both_paths() {
    for k in paths() {
        for n in 0..70 {
            let (a, b) = (data(n, 1.0), data(n + n % 3, 7.0));
            let d = k.dot(&a, &b);
            let plain: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            let abs: f64 = a.iter().zip(&b).map(|(x, y)| (x * y).abs()).sum();
            assert!(
                (d - plain).abs() <= bound(n, abs),
                "{} dot n {n}: {d} vs {plain}",
                k.name()
            );
            assert_eq!(
                d.to_bits(),
                dot_in_order(&a, &b, madd(k)).to_bits(),
                "{} dot n {n} leaves the documented order",
                k.name()
            );
        }
    }
}

#[test]
fn axpy_on_both_paths() {
    for k in paths() {
        for n in [0usize, 1, 5, 16, 33] {
            let (x, y0) = (data(n, 2.0), data(n, 3.0));
            let mut y = y0.clone();
            k.axpy(-1.25, &x, &mut y);
            for j in 0..n {
                assert_eq!(
                    y[j].to_bits(),
                    madd(k)(-1.25, x[j], y0[j]).to_bits(),
                    "{} axpy n {n} j {j}",
                    k.name()
                );
            }
        }
    }
}

/// `Kernels::rows`' documented order for one row's dot product.
fn row_dot_in_order(row: &[f64], x: &[f64], madd: fn(f64, f64, f64) -> f64) -> f64 {
    let n = row.len();
    let full = n / 8 * 8;
    let mut a = [0.0f64; 8];
    for j in 0..full {
        a[j % 8] = madd(row[j], x[j], a[j % 8]);
    }
    let mut s = ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
    for j in full..n {
        s = madd(row[j], x[j], s);
    }
    s
}

/// Every length from 0 to 40 (the 8-wide body and every tail), both directions at once and
/// apart, through `row_block` with 1 to 7 rows (its 4-, 2- and 1-row passes).
#[test]
fn rows_on_both_paths() {
    let alpha_all = [0.5, -1.5, 2.0, 0.25, -0.75, 1.25, 3.0];
    for k in paths() {
        for n in 0..40 {
            for count in 1..=7 {
                let r: Vec<Vec<f64>> = (0..count).map(|s| data(n, s as f64)).collect();
                let x = data(n, 9.0);
                let alpha = &alpha_all[..count];
                let y0 = data(n, 5.0);
                let (mut y, mut y_rows) = (y0.clone(), vec![0.5; count]);
                k.row_block::<true, true>(count, |q| &r[q], &x, alpha, &mut y, &mut y_rows);
                let (mut y_only, mut rows_only) = (y0.clone(), vec![0.0; count]);
                k.row_block::<false, true>(count, |q| &r[q], &x, alpha, &mut y_only, &mut []);
                k.row_block::<true, false>(count, |q| &r[q], &x, &[], &mut [], &mut rows_only);
                for q in 0..count {
                    let plain: f64 = r[q].iter().zip(&x).map(|(a, b)| a * b).sum();
                    let abs: f64 = r[q].iter().zip(&x).map(|(a, b)| (a * b).abs()).sum();
                    assert!(
                        (rows_only[q] - plain).abs() <= bound(n, abs),
                        "{} rows n {n} row {q}",
                        k.name()
                    );
                    let want = row_dot_in_order(&r[q], &x, madd(k));
                    assert_eq!(rows_only[q].to_bits(), want.to_bits(), "{} n {n}", k.name());
                    assert_eq!(y_rows[q].to_bits(), (0.5 + want).to_bits());
                }
                for j in 0..n {
                    let mut want = y0[j];
                    for q in 0..count {
                        want = madd(k)(alpha[q], r[q][j], want);
                    }
                    let plain = y0[j] + (0..count).map(|q| alpha[q] * r[q][j]).sum::<f64>();
                    let abs =
                        y0[j].abs() + (0..count).map(|q| (alpha[q] * r[q][j]).abs()).sum::<f64>();
                    assert!((y[j] - plain).abs() <= bound(count + 1, abs));
                    assert_eq!(y[j].to_bits(), want.to_bits(), "{} col {j}", k.name());
                    assert_eq!(y_only[j].to_bits(), want.to_bits());
                }
            }
        }
    }
}

/// Lengths that leave every tail of the 4-mode blocks.
#[test]
fn lanes_dot_and_combine_on_both_paths() {
    let f = [0.3, -1.1, 0.7, 2.0];
    for k in paths() {
        for n in [0usize, 1, 3, 4, 7, 10, 13, 64] {
            let (l, x) = (lanes(n, 0.0), data(n, 2.0));
            let d = k.lanes_dot(&l, &x);
            for w in 0..4 {
                let plain: f64 = (0..n).map(|j| l[j][w] * x[j]).sum();
                let abs: f64 = (0..n).map(|j| (l[j][w] * x[j]).abs()).sum();
                assert!((d[w] - plain).abs() <= bound(n, abs), "{} n {n}", k.name());
                let mut acc = [0.0f64; 4];
                for j in 0..n {
                    acc[j % 4] = madd(k)(l[j][w], x[j], acc[j % 4]);
                }
                let want = (acc[0] + acc[1]) + (acc[2] + acc[3]);
                assert_eq!(
                    d[w].to_bits(),
                    want.to_bits(),
                    "{} lanes_dot n {n}",
                    k.name()
                );
            }
            let y0 = data(n, 4.0);
            let mut y = y0.clone();
            k.lanes_combine(&l, f, &mut y);
            for j in 0..n {
                // No fused multiply-add on either path: the plain expression's bits.
                let m = l[j];
                let want = y0[j] + ((m[0] * f[0] + m[1] * f[1]) + (m[2] * f[2] + m[3] * f[3]));
                assert_eq!(y[j].to_bits(), want.to_bits(), "{} combine n {n}", k.name());
            }
        }
    }
}

/// `lanes_cross` is, entry by entry, `lanes_dot` of the first lanes with the weighted second
/// ones (its documented definition, bit for bit on each path: the implicit contacts' W keeps
/// its bits), and within the rounding bound of a plain sum; every tail length, unequal lengths.
#[test]
fn lanes_cross_is_lanes_dot_of_the_weighted_lanes() {
    for k in paths() {
        for (na, nb, nw) in [
            (0usize, 0usize, 0usize),
            (1, 1, 1),
            (3, 3, 3),
            (7, 9, 8),
            (13, 13, 13),
            (64, 64, 64),
            (501, 500, 502),
        ] {
            let (a, b, w) = (lanes(na, 0.0), lanes(nb, 3.0), data(nw, 5.0));
            let n = na.min(nb).min(nw);
            let got = k.lanes_cross(&a, &b, &w);
            for j in 0..4 {
                let x: Vec<f64> = (0..n).map(|q| w[q] * b[q][j]).collect();
                let want = k.lanes_dot(&a[..n], &x);
                for i in 0..4 {
                    assert_eq!(
                        got[j][i].to_bits(),
                        want[i].to_bits(),
                        "{} lanes_cross n {n} ({j}, {i})",
                        k.name()
                    );
                    let plain: f64 = (0..n).map(|q| a[q][i] * x[q]).sum();
                    let abs: f64 = (0..n).map(|q| (a[q][i] * x[q]).abs()).sum();
                    assert!(
                        (got[j][i] - plain).abs() <= bound(n, abs),
                        "{} n {n}",
                        k.name()
                    );
                }
            }
        }
    }
}

/// The DST passes do the definition's multiplies and adds in its order, so every path gives
/// its bits; n = 8 has no full vector pass, 256 many plus a remainder.
#[test]
fn dst_passes_on_both_paths() {
    for k in paths() {
        for n in [8usize, 22, 256] {
            let (a, b) = (data(n, 0.1), data(n, 0.7));
            let sines: Vec<f64> = (0..=n / 2).map(|j| (j as f64 * 0.37).sin()).collect();
            let mut buf = vec![[9.0, 9.0]; n];
            k.dst_fold(&a, &b, &sines, &mut buf);
            assert_eq!(buf[0], [0.0, 0.0]);
            for j in 1..=n / 2 {
                let s = sines[j];
                let (pa, qa) = (s * (a[j] + a[n - j]), 0.5 * (a[j] - a[n - j]));
                let (pb, qb) = (s * (b[j] + b[n - j]), 0.5 * (b[j] - b[n - j]));
                assert_eq!(buf[j], [pa + qa, pb + qb], "{} fold n {n} j {j}", k.name());
                assert_eq!(buf[n - j], [pa - qa, pb - qb], "{} fold n {n}", k.name());
            }
            let back = [0.25, 4.0];
            let mut out: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; n / 2]);
            let [ra, rb, ea, eb] = &mut out;
            k.dst_unfold(&buf, back, [ra, rb, ea, eb]);
            for j in 1..n / 2 {
                let (z, zc) = (buf[j], buf[n - j]);
                assert_eq!(
                    out[0][j],
                    0.5 * (z[0] + zc[0]) * back[0],
                    "{} n {n}",
                    k.name()
                );
                assert_eq!(out[1][j], 0.5 * (z[1] + zc[1]) * back[1]);
                assert_eq!(out[2][j], 0.5 * (z[1] - zc[1]) * back[0]);
                assert_eq!(out[3][j], 0.5 * (zc[0] - z[0]) * back[1]);
            }
        }
    }
}

/// `Σ_j block[j · stride + base] x[j]` lane by lane in increasing j, added to `acc`.
fn lane_pass(
    acc: &mut [f64; 4],
    block: &[[f64; 4]],
    (stride, base): (usize, usize),
    x: &[[f64; 4]],
    madd: fn(f64, f64, f64) -> f64,
) {
    for (j, xj) in x.iter().enumerate() {
        for l in 0..4 {
            acc[l] = madd(block[j * stride + base][l], xj[l], acc[l]);
        }
    }
}

/// Slab lanes of `m` modes and `p` fasteners: the two phases apart (the rail's part of f
/// comes in between), the reaction with and without the damping block.
#[test]
fn slab_lanes_on_both_paths() {
    for k in paths() {
        for (m, p) in [(SLAB_CHUNK, SLAB_CHUNK), (2 * SLAB_CHUNK, SLAB_CHUNK)] {
            // S is p × m; `st[j][k] = S[k][j]`, `s[k][i] = S[k][i]`; K and C are m × m.
            let st = lanes(p * m, 0.0);
            let s: Vec<[f64; 4]> = (0..p * m).map(|e| st[(e % m) * p + e / m]).collect();
            let (kt, ct) = (lanes(m * m, 100.0), lanes(m * m, 200.0));
            let (comb, u, v) = (lanes(m, 300.0), lanes(m, 400.0), lanes(m, 500.0));
            let f_rail = lanes(p, 600.0);
            let (mut f, mut out) = (vec![[9.0; 4]; p], vec![[0.0; 4]; m]);
            k.slab_lanes::<true, false>(
                m,
                p,
                [&st, &[], &[], &[]],
                &comb,
                &[],
                &[],
                &mut f,
                &mut [],
            );
            for q in 0..p {
                let mut want = [0.0; 4];
                lane_pass(&mut want, &st, (p, q), &comb, madd(k));
                for l in 0..4 {
                    let plain: f64 = (0..m).map(|j| st[j * p + q][l] * comb[j][l]).sum();
                    let abs: f64 = (0..m).map(|j| (st[j * p + q][l] * comb[j][l]).abs()).sum();
                    assert!((f[q][l] - plain).abs() <= bound(m, abs), "{} f", k.name());
                    assert_eq!(f[q][l].to_bits(), want[l].to_bits(), "{} f {q}", k.name());
                    f[q][l] += f_rail[q][l];
                }
            }
            for damped in [true, false] {
                let c: &[[f64; 4]] = if damped { &ct } else { &[] };
                k.slab_lanes::<false, true>(m, p, [&[], &s, &kt, c], &[], &u, &v, &mut f, &mut out);
                for i in 0..m {
                    let mut want = [0.0; 4];
                    lane_pass(&mut want, &s, (m, i), &f, madd(k));
                    lane_pass(&mut want, &kt, (m, i), &u, madd(k));
                    if damped {
                        lane_pass(&mut want, &ct, (m, i), &v, madd(k));
                    }
                    for l in 0..4 {
                        let terms: Vec<f64> = (0..p)
                            .map(|q| st[i * p + q][l] * f[q][l])
                            .chain((0..m).map(|j| kt[j * m + i][l] * u[j][l]))
                            .chain(
                                (0..m)
                                    .filter(|_| damped)
                                    .map(|j| ct[j * m + i][l] * v[j][l]),
                            )
                            .collect();
                        let plain: f64 = terms.iter().sum();
                        let abs: f64 = terms.iter().map(|t| t.abs()).sum();
                        assert!(
                            (out[i][l] - plain).abs() <= bound(terms.len(), abs),
                            "{} out {i} lane {l} damped {damped}",
                            k.name()
                        );
                        assert_eq!(out[i][l].to_bits(), want[l].to_bits(), "{}", k.name());
                    }
                }
            }
        }
    }
}

/// `wide` runs its closure (compiled for AVX2 + FMA on the native path) and never fuses a
/// multiply and an add the code writes apart: the plain expression's bits on every path.
#[test]
fn wide_keeps_the_bits() {
    #[inline(always)]
    fn body(a: &[f64], b: &[f64], out: &mut [f64]) {
        for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
            *o = x * y + 0.3 * x;
        }
    }
    let (a, b) = (data(203, 0.5), data(203, 1.5));
    for k in paths() {
        let mut out = vec![0.0; a.len()];
        k.wide(
            #[inline(always)]
            || body(&a, &b, &mut out),
        );
        for j in 0..a.len() {
            let want = a[j] * b[j] + 0.3 * a[j];
            assert_eq!(out[j].to_bits(), want.to_bits(), "{} j {j}", k.name());
        }
    }
}

/// The paths against each other on a long dot product: within the rounding bound. And on one
/// where fusing shows: `1·(−1) + (1 + 2⁻²⁷)²` is exactly `2⁻²⁶ + 2⁻⁵⁴`; rounding the square
/// first loses the `2⁻⁵⁴`, so the portable path gives `2⁻²⁶` and the native path the exact value
/// (which shows that it does fuse).
#[test]
fn the_paths_agree_within_rounding_and_the_native_one_fuses() {
    let Some(native) = Kernels::native() else {
        eprintln!("note: this CPU lacks AVX2 or FMA; only the portable kernels exist");
        return;
    };
    let (a, b) = (data(1000, 0.25), data(1000, 3.5));
    let abs: f64 = a.iter().zip(&b).map(|(x, y)| (x * y).abs()).sum();
    let (p, q) = (Kernels::PORTABLE.dot(&a, &b), native.dot(&a, &b));
    assert!((p - q).abs() <= bound(a.len(), abs), "{p} vs {q}");
    let e = 2f64.powi(-27);
    let (x, y) = ([1.0, 1.0 + e], [-1.0, 1.0 + e]);
    assert_eq!(Kernels::PORTABLE.dot(&x, &y), 2f64.powi(-26));
    assert_eq!(native.dot(&x, &y), 2f64.powi(-26) + 2f64.powi(-54));
}

/// The switch: `portable`, `native` (refused without AVX2 + FMA), `auto` or unset (native
/// where the CPU has it); anything else refused with the accepted values; the active path is
/// what this process's environment asks for.
#[test]
fn the_kernels_setting() {
    let default = Kernels::native().unwrap_or(Kernels::PORTABLE);
    assert_eq!(Kernels::from_setting(None).unwrap(), default);
    assert_eq!(Kernels::from_setting(Some("auto")).unwrap(), default);
    assert_eq!(Kernels::from_setting(Some(" ")).unwrap(), default);
    assert_eq!(
        Kernels::from_setting(Some("portable")).unwrap(),
        Kernels::PORTABLE
    );
    match Kernels::native() {
        Some(n) => {
            assert_eq!(Kernels::from_setting(Some("native")).unwrap(), n);
            assert_eq!(n.name(), "native");
        }
        None => {
            let e = Kernels::from_setting(Some("native"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(KERNELS_ENV) && e.contains("lacks AVX2 or FMA"),
                "{e}"
            );
        }
    }
    let e = Kernels::from_setting(Some("fast")).unwrap_err().to_string();
    assert!(
        e.contains(KERNELS_ENV) && e.contains("\"fast\"") && e.contains("`portable`, `native`"),
        "{e}"
    );
    assert_eq!(Kernels::active(), Kernels::from_env().unwrap_or(default));
}

#[test]
fn axpy_dot_is_axpy_then_dot_on_both_paths() {
    // The fused pass must give the bits of `axpy` followed by `dot` on the updated vector
    // (the Lanczos re-orthogonalisation relies on it to keep every limit to the bit), on
    // both paths, across the 16-, 4- and 1-element stretches of the dot's order.
    for k in paths() {
        for n in [0usize, 1, 3, 4, 5, 15, 16, 17, 20, 33, 70, 1001] {
            let (x, y0, next) = (data(n, 2.0), data(n, 3.0), data(n, 5.0));
            let mut want = y0.clone();
            k.axpy(-0.7, &x, &mut want);
            let want_dot = k.dot(&want, &next);
            let mut got = y0.clone();
            let got_dot = k.axpy_dot(-0.7, &x, &mut got, &next);
            assert_eq!(got_dot.to_bits(), want_dot.to_bits(), "{} n {n}", k.name());
            for j in 0..n {
                assert_eq!(
                    got[j].to_bits(),
                    want[j].to_bits(),
                    "{} n {n} j {j}",
                    k.name()
                );
            }
        }
    }
}
