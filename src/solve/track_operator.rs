//! Evaluation of the track's internal generalised forces `K u + C u̇` at every step, three ways:
//!
//! * [`TrackOperator::Structured`] (default), which uses the structure of the track:
//!   - the rail's and the support layer's sine series on one uniform grid ([`SineGrid`]): one
//!     FFT gives both beams' values at the grid nodes, each fastener reads the rail from the
//!     few nodes of its window, each slab's modes read the support from the nodes under the
//!     slab ([`GridRows`]), and the forces go back the same way (the transpose: one more FFT);
//!   - each slab's fastener and mortar blocks, four slabs per vector pass
//!     ([`SlabBlocks`]);
//!   - the mortar's part of the support block as a multiple of the identity plus a low-rank
//!     correction ([`ShiftedLowRank`]; rank 0 for intact uniform mortar);
//!   - the mortar damping folded into the stiffness product where it is proportional
//!     (`C = α K` ⇒ `K u + C u̇ = K (u + α u̇)`).
//! * [`TrackOperator::Dense`]: the assembled dense matrices (what a straightforward
//!   implementation does).
//! * [`TrackOperator::Direct`]: the paper's formulation evaluated literally, every fastener
//!   and every mortar spring summed over all modes at every step — the reference the others are
//!   checked against.
//!
//! Dense and Direct compute the same forces and differ only in rounding. The structured path's
//! grid reproduces the point sums to about 1e-11 of their scale (measured when it is built and
//! printed by `slabtrack bench`), so its runs agree with the others to about 1e-12 of a peak:
//! three decades inside the 1e-9 the benchmark and the tests hold it to.

use nalgebra::{DMatrix, DVectorView, DVectorViewMut};

use crate::numerics::kernels::row_block;
use crate::numerics::lanczos::seeded_uniform;
use crate::numerics::sine_grid::{GridRows, GridScratch, SineGrid, MIN_OVERSAMPLING};
use crate::numerics::slab_blocks::{SlabBlock, SlabBlocks};

use crate::error::{Error, Result};
use crate::model::track::{
    same_mortar_layout, ModalSpring, TrackModel, COUPLING_PROBES, DENSE_ASSEMBLY_DOF,
};
use crate::params::TrackOperator;

/// Largest accepted difference of the sine grid's maps from the exact point sums (relative to
/// the rail mode amplitude, and to the largest slab–support entry): two decades inside the
/// 1e-9 of the forces the structured operator is held to against the dense one.
const GRID_TOLERANCE: f64 = 1e-10;

/// A dense block stored row-major.
#[derive(Debug, Clone)]
struct Block {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl Block {
    fn from_fn(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        Block { rows, cols, data }
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// `y_rows += B x_cols` (`DOT`) and `y_cols += Bᵀ x_rows` (`AXPY`) in one pass over B,
    /// four rows at a time.
    fn sweep<const DOT: bool, const AXPY: bool>(
        &self,
        x_cols: &[f64],
        y_rows: &mut [f64],
        x_rows: &[f64],
        y_cols: &mut [f64],
    ) {
        row_block::<DOT, AXPY>(self.rows, |r| self.row(r), x_cols, x_rows, y_cols, y_rows);
    }

    /// `y += B x`.
    fn mul_add(&self, x: &[f64], y: &mut [f64]) {
        self.sweep::<true, false>(x, y, &[], &mut []);
    }
}

/// A symmetric matrix as `σ I + V diag(w) Vᵀ`: the CA mortar's part of the support block.
///
/// Uniform intact mortar under sine modes is a multiple of the identity (the modes are
/// orthogonal under the discrete sum over evenly spaced springs, and under the integral for
/// continuous mortar); a defect, a cut last slab or a different unit length change it only over a
/// short stretch of track, which the modes resolve with a few dozen functions. So the
/// eigenvalues cluster at one value σ (their median) and only the eigenpairs away from it are
/// kept: those within `1e-13` of the largest eigenvalue's magnitude are dropped, which changes a
/// product by less than `n · 1e-13` of its scale (n = 200: 2e-11, inside the 1e-9 the operator
/// is held to; tested against the dense and per-spring paths). The threshold sits above the
/// eigen-solver's own rounding (~`n ε` = 2e-14), so intact mortar keeps none.
#[derive(Debug, Clone)]
struct ShiftedLowRank {
    shift: f64,
    /// Kept eigenvectors as rows.
    vectors: Block,
    /// Their eigenvalues minus the shift.
    weights: Vec<f64>,
}

impl ShiftedLowRank {
    fn new(m: DMatrix<f64>) -> Self {
        let n = m.nrows();
        if n == 0 {
            return ShiftedLowRank {
                shift: 0.0,
                vectors: Block::from_fn(0, 0, |_, _| 0.0),
                weights: Vec::new(),
            };
        }
        let (sigma, identity) = Self::identity_test(m.diagonal().iter().copied().collect(), |s| {
            m.iter()
                .enumerate()
                .map(|(e, v)| if e % (n + 1) == 0 { v - s } else { *v })
                .fold(0.0f64, |a, v| a + v * v)
                .sqrt()
        });
        if let Some(identity) = identity {
            return identity;
        }
        // Symmetrise the rounding of the assembly before the eigen-decomposition.
        let sym = (&m + m.transpose()) * 0.5;
        if n > Self::DENSE_MAX {
            if let Some(low) = Self::from_subspace(n, &|x| &sym * x, sigma) {
                return low;
            }
        }
        let eig = sym.symmetric_eigen();
        Self::keeping(eig.eigenvalues.as_slice(), &eig.eigenvectors)
    }

    /// [`new`](Self::new) for the mortar part given as its [`SineGram`], without forming it
    /// above [`DENSE_MAX`](Self::DENSE_MAX) modes: the same median and Frobenius test (entries
    /// computed one by one), then the subspace decomposition on the Gram's products. Only if
    /// that declines (rank above n/4, a long defect) is the block formed and decomposed in full.
    fn from_gram(g: &SineGram) -> Self {
        let n = g.n;
        if n <= Self::DENSE_MAX {
            return Self::new(g.dense());
        }
        let (sigma, identity) =
            Self::identity_test((0..n).map(|i| g.entry(i, i)).collect(), |s| g.off_norm(s));
        if let Some(identity) = identity {
            return identity;
        }
        Self::from_subspace(n, &|x| g.mul(x), sigma).unwrap_or_else(|| {
            // The Gram is symmetric as formed.
            let eig = g.dense().symmetric_eigen();
            Self::keeping(eig.eigenvalues.as_slice(), &eig.eigenvectors)
        })
    }

    /// The median σ of a symmetric matrix's diagonal `diag`, and σ I if the matrix already is
    /// that to the threshold (intact evenly spaced mortar): with E = M − σ I, every eigenvalue
    /// lies within ‖E‖₂ ≤ ‖E‖_F of σ (Weyl), so ‖E‖_F (`off(σ)`) ≤ 1e-13 · max|M_ii| keeps no
    /// eigenpair under the rule of [`keeping`](Self::keeping): no need to decompose (that is
    /// most of a baseline run's preparation otherwise).
    fn identity_test(mut diag: Vec<f64>, off: impl FnOnce(f64) -> f64) -> (f64, Option<Self>) {
        let n = diag.len();
        diag.sort_by(f64::total_cmp);
        let sigma = diag[n / 2];
        let diag_scale = diag.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let identity = (off(sigma) <= 1e-13 * diag_scale).then(|| ShiftedLowRank {
            shift: sigma,
            vectors: Block::from_fn(0, n, |_, _| 0.0),
            weights: Vec::new(),
        });
        (sigma, identity)
    }

    /// Support mode counts up to which the mortar part is decomposed in full (dense symmetric
    /// eigen-solver, O(n³): 0.01 s at n = 200, 9 s at n = 1600); above, on a subspace
    /// ([`from_subspace`](Self::from_subspace), O(n² r)). The paper's tracks (n ≤ 400) keep
    /// the full decomposition and its bits.
    const DENSE_MAX: usize = 512;

    /// The rule of [`new`](Self::new) on eigenpairs (`values[i]`, column i of `vectors`) that
    /// hold all of the matrix's eigenvalues away from their median: σ is that median, and the
    /// pairs farther than 1e-13 of the largest magnitude from it are kept.
    fn keeping(values: &[f64], vectors: &DMatrix<f64>) -> Self {
        let n = vectors.nrows();
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let shift = sorted[sorted.len() / 2];
        let scale = sorted.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let keep: Vec<usize> = (0..values.len())
            .filter(|&i| (values[i] - shift).abs() > 1e-13 * scale)
            .collect();
        let vectors = Block::from_fn(keep.len(), n, |r, j| vectors[(j, keep[r])]);
        let weights: Vec<f64> = keep.iter().map(|&i| values[i] - shift).collect();
        ShiftedLowRank {
            shift,
            vectors,
            weights,
        }
    }

    /// [`new`](Self::new) for the n × n matrix `a = σ I + E` given by its products with
    /// blocks of vectors (`product(x) = a x`), E of low rank r, without the O(n³)
    /// eigen-solver: Rayleigh–Ritz on S = span(Ω, (a − σ₀ I) Ω) for a seeded random n × b
    /// block Ω (σ₀: the median diagonal entry, which only spares the rounding of σ Ω). Once
    /// b ≥ r, S contains the range of E and is invariant under `a`, so its 2b Ritz pairs are
    /// eigenpairs of `a`: the r away from σ and b or more at σ, whose median is then σ; the
    /// pairs of `a` outside S are all at σ. Then [`keeping`](Self::keeping) gives the same
    /// operator as the full decomposition to its rounding. Accepted when eight fresh random
    /// probes p give `‖(a − σ I − V W Vᵀ) p‖ ≤ 1e-12 · scale · ‖p‖` (the truncation itself
    /// leaves at most 1e-13 of scale); otherwise b doubles from 16. `None` when b would pass
    /// n/4, where the full decomposition costs about as much.
    fn from_subspace(
        n: usize,
        product: &dyn Fn(&DMatrix<f64>) -> DMatrix<f64>,
        sigma0: f64,
    ) -> Option<Self> {
        let mut uniform = seeded_uniform(0x5ec7);
        let mut random = |cols: usize| DMatrix::from_fn(n, cols, |_, _| uniform());
        let probes = random(8);
        let a_probes = product(&probes);
        let mut b = 16;
        while b <= n / 4 {
            let omega = random(b);
            let mut basis = DMatrix::zeros(n, 2 * b);
            basis.columns_mut(0, b).copy_from(&omega);
            let shifted = product(&omega) - &omega * sigma0;
            basis.columns_mut(b, b).copy_from(&shifted);
            let q = basis.qr().q();
            let t = q.transpose() * product(&q);
            let eig = ((&t + t.transpose()) * 0.5).symmetric_eigen();
            let ritz = &q * &eig.eigenvectors;
            let low = Self::keeping(eig.eigenvalues.as_slice(), &ritz);
            let scale = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let worst = (0..probes.ncols())
                .map(|c| {
                    let p = probes.column(c);
                    let mut y: Vec<f64> = a_probes.column(c).iter().map(|v| -v).collect();
                    low.mul_add(p.as_slice(), &mut y, &mut vec![0.0; low.rank()]);
                    let err = y.iter().map(|v| v * v).sum::<f64>().sqrt();
                    err / p.norm()
                })
                .fold(0.0f64, f64::max);
            if worst <= 1e-12 * scale {
                return Some(low);
            }
            b *= 2;
        }
        None
    }

    /// `y += (σ I + V diag(w) Vᵀ) x`, with the projections `Vᵀ x` in `proj` (at least
    /// [`rank`](Self::rank) values).
    fn mul_add(&self, x: &[f64], y: &mut [f64], proj: &mut [f64]) {
        for (yi, xi) in y.iter_mut().zip(x) {
            *yi += self.shift * xi;
        }
        if self.weights.is_empty() {
            return;
        }
        let proj = &mut proj[..self.weights.len()];
        proj.iter_mut().for_each(|p| *p = 0.0);
        self.vectors.mul_add(x, proj);
        for (p, w) in proj.iter_mut().zip(&self.weights) {
            *p *= w;
        }
        self.vectors.sweep::<false, true>(&[], &mut [], proj, y);
    }

    /// Number of kept eigenpairs.
    fn rank(&self) -> usize {
        self.weights.len()
    }
}

/// The mortar's part of the support block from the mortar points' cosine sums
/// ([`TrackModel::support_mortar_sums`]): `G_ij = h (s_{|i−j|} − s_{i+j+2})`, i, j = 0..n
/// (`W_i W_j = (a²/2)[cos((i−j)θ) − cos((i+j+2)θ)]` for the modes `W_i = a sin((i+1)θ)`, so
/// h = a²/2), the same entries the dense assembly adds to K. Multiplied without forming it:
/// `G x` is the convolution of the even sequence s with the odd extension of x about −1
/// (`z_k = x_k`, `z_{−1} = 0`, `z_{−k−2} = −x_k`), one FFT pair per two vectors (O(n log n)
/// instead of the n² of the block).
struct SineGram {
    n: usize,
    h: f64,
    sums: Vec<f64>,
    /// The transform of the even sequence `s_{|m|}`, m = −2n..=2n, at index m + 2n.
    kernel: Vec<rustfft::num_complex::Complex<f64>>,
    fft: std::sync::Arc<dyn rustfft::Fft<f64>>,
}

impl SineGram {
    /// The Gram of `n` modes from the sums `s_j`, j = 0..=2n, times `h`.
    fn new(h: f64, sums: &[f64], n: usize) -> Self {
        use rustfft::num_complex::Complex;
        assert_eq!(sums.len(), 2 * n + 1, "the sums run over j = 0..=2n");
        // The linear convolution of 4n + 1 with 2n + 1 values needs 6n + 1 points.
        let len = crate::numerics::sine_grid::smooth_length(6 * n + 2);
        let fft = crate::numerics::kernels::inverse_fft(len);
        let mut kernel = vec![Complex::new(0.0, 0.0); len];
        for m in 0..=4 * n {
            kernel[m] = Complex::new(sums[m.abs_diff(2 * n)], 0.0);
        }
        fft.process(&mut kernel);
        SineGram {
            n,
            h,
            sums: sums.to_vec(),
            kernel,
            fft,
        }
    }

    fn entry(&self, i: usize, j: usize) -> f64 {
        self.h * (self.sums[i.abs_diff(j)] - self.sums[i + j + 2])
    }

    fn dense(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.n, self.n, |i, j| self.entry(i, j))
    }

    /// `‖G − σ I‖_F` from the entries one by one: per column j the squares summed over i in
    /// increasing order from 0.0, the columns' sums added in increasing j from −0.0 (the bits
    /// of a fold over i per column, then `sum` over the columns). O(n²) terms as such a fold,
    /// but [`OFF_NORM_CHAINS`](Self::OFF_NORM_CHAINS) columns at a time as independent chains
    /// instead of one addition's latency per entry (36 million at 6 000 support modes).
    fn off_norm(&self, sigma: f64) -> f64 {
        const C: usize = SineGram::OFF_NORM_CHAINS;
        let n = self.n;
        let mut total = -0.0f64;
        for j0 in (0..n).step_by(C) {
            let cols = C.min(n - j0);
            let mut acc = [0.0f64; C];
            for i in 0..n {
                for (c, a) in acc.iter_mut().enumerate().take(cols) {
                    let j = j0 + c;
                    let v = self.entry(i, j) - if i == j { sigma } else { 0.0 };
                    *a += v * v;
                }
            }
            for a in &acc[..cols] {
                total += a;
            }
        }
        total.sqrt()
    }

    /// Columns whose sums [`off_norm`](Self::off_norm) runs side by side.
    const OFF_NORM_CHAINS: usize = 8;

    /// `G x` for each column of x, two columns per transform (as its real and imaginary
    /// parts: the kernel is real).
    fn mul(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        use rustfft::num_complex::Complex;
        let (n, len) = (self.n, self.kernel.len());
        let mut out = DMatrix::zeros(n, x.ncols());
        let mut buf = vec![Complex::new(0.0, 0.0); len];
        for c0 in (0..x.ncols()).step_by(2) {
            let pair = |k: usize| {
                let im = if c0 + 1 < x.ncols() {
                    x[(k, c0 + 1)]
                } else {
                    0.0
                };
                Complex::new(x[(k, c0)], im)
            };
            buf.iter_mut().for_each(|b| *b = Complex::new(0.0, 0.0));
            // z_k at index k + n + 1 (k = −n−1..n−1).
            for k in 0..n {
                buf[k + n + 1] = pair(k);
                buf[n - 1 - k] = -pair(k);
            }
            self.fft.process(&mut buf);
            // Forward transform of the product as the conjugate of the inverse one.
            for (b, a) in buf.iter_mut().zip(&self.kernel) {
                *b = (*b * a).conj();
            }
            self.fft.process(&mut buf);
            let w = self.h / len as f64;
            for i in 0..n {
                let y = buf[i + 3 * n + 1].conj() * w;
                out[(i, c0)] = y.re;
                if c0 + 1 < x.ncols() {
                    out[(i, c0 + 1)] = y.im;
                }
            }
        }
        out
    }
}

/// Largest difference of the products of `rows` with the node values of the series-`s`
/// coefficients `z` from the `exact` products, relative to `scale ‖z‖₂`: how well the grid's
/// map reproduces the point sums on a probe vector, O(nodes log nodes + rows × window) instead
/// of one FFT per row. For a seeded random z (independent entries) a row's error is about the
/// root mean square of its entries' errors times ‖z‖₂, so with `scale` the map's largest exact
/// entry (or the mode amplitude) this measures what [`coupling_error`] and [`fastener_error`]
/// measure entry by entry, as a root mean square over each row instead of its maximum. It is
/// the weaker check: a grid's largest errors sit in few entries (the highest modes), so a grid
/// that misses [`GRID_TOLERANCE`] entry by entry can pass here (measured: 1.7e-10 entry by
/// entry against 3.4e-12 probed, a fiftieth; `the_probed_fastener_error_sees_the_entrywise_one`).
/// The forces it lets through still agree with the exact ones to ~1e-13 of a run's forces
/// (tests/physics_long_track.rs), far inside the operator's 1e-9.
fn probed_error(
    grid: &SineGrid,
    rows: &GridRows,
    s: usize,
    z: &[f64],
    exact: &[f64],
    scale: f64,
) -> f64 {
    if scale == 0.0 {
        return 0.0;
    }
    let mut w = grid.scratch();
    let mut g = [vec![0.0; grid.padded_len()], vec![0.0; grid.padded_len()]];
    let [g0, g1] = &mut g;
    let input: [&[f64]; 2] = if s == 0 { [z, &[]] } else { [&[], z] };
    grid.node_values(&mut w, input, [g0, g1]);
    let mut y = vec![0.0; exact.len()];
    rows.mul_add(&g[s], &mut y);
    let norm = z.iter().map(|v| v * v).sum::<f64>().sqrt();
    y.iter()
        .zip(exact)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
        / (scale * norm)
}

/// [`fastener_error`] by probes ([`probed_error`]): the fastener rows' products with
/// [`COUPLING_PROBES`] seeded random rail vectors z against the exact `Σ_j z_j a sin(jπx_f/l)`,
/// relative to the amplitude a (times ‖z‖₂). O(fasteners × modes) per probe.
fn probed_fastener_error(grid: &SineGrid, fasteners: &GridRows, t: &TrackModel) -> f64 {
    let mut uniform = seeded_uniform(0xfa57);
    let probes: Vec<Vec<f64>> = (0..COUPLING_PROBES)
        .map(|_| (0..t.rail.count).map(|_| uniform()).collect())
        .collect();
    let exact = exact_fastener_sums(&t.rail, &t.fasteners, &probes);
    probes
        .iter()
        .zip(&exact)
        .map(|(z, exact)| probed_error(grid, fasteners, 0, z, exact, t.rail.amplitude()))
        .fold(0.0, f64::max)
}

/// `Σ_j z_j Y_j(x_f)` for every fastener f and probe z (index: probe, then fastener), with the
/// rail's mode values `Y_j(x_f)` of [`SineModes::eval_into`] summed over j = 1..=modes in
/// increasing order from −0.0: the bits of `values.iter().zip(z).map(|(v, z)| v * z).sum()`
/// per fastener and probe. Four fasteners' values at a time
/// ([`SineModes::eval_lanes`], the same bits as `eval_into`), once for every probe, and their
/// sums side by side as independent chains: O(fasteners × modes) as before, but not waiting
/// on one addition's latency per term (a 2 km track's 3 077 fasteners × 10 000 modes).
///
/// [`SineModes::eval_into`]: crate::model::beam::SineModes::eval_into
/// [`SineModes::eval_lanes`]: crate::model::beam::SineModes::eval_lanes
fn exact_fastener_sums(
    rail: &crate::model::beam::SineModes,
    fasteners: &[crate::model::track::FastenerSite],
    probes: &[Vec<f64>],
) -> Vec<Vec<f64>> {
    let nr = rail.count;
    let mut out = vec![vec![0.0; fasteners.len()]; probes.len()];
    let mut values = vec![[0.0f64; 4]; nr];
    crate::numerics::kernels::wide(
        #[inline(always)]
        || {
            for (g, chunk) in fasteners.chunks(4).enumerate() {
                // A short last group reads NaN positions, which give zeros (not kept).
                let xs: [f64; 4] =
                    std::array::from_fn(|q| chunk.get(q).map_or(f64::NAN, |f| f.x_m));
                rail.eval_lanes(xs, &mut values);
                for (z, out) in probes.iter().zip(out.iter_mut()) {
                    let mut acc = [-0.0f64; 4];
                    for (v, zj) in values.iter().zip(z) {
                        for q in 0..4 {
                            acc[q] += v[q] * zj;
                        }
                    }
                    for (q, a) in acc.iter().enumerate().take(chunk.len()) {
                        out[4 * g + q] = *a;
                    }
                }
            }
        },
    );
    out
}

/// The structured evaluation. Read only once built: [`apply`](Self::apply) works in a
/// [`StructuredScratch`] the caller owns, so one prepared operator serves every run (and the
/// stability analysis) by reference.
#[derive(Debug, Clone)]
pub struct StructuredTrack {
    n: usize,
    nr: usize,
    rail_k_diag: Vec<f64>,
    rail_c_diag: Vec<f64>,
    /// The slab coordinates' diagonal apart from the mortar springs (bending, traditional
    /// mortar): stiffness and damping.
    slab_k_diag: Vec<f64>,
    slab_c_diag: Vec<f64>,
    /// The grid of the rail's (series 0) and the support's (series 1) sine modes.
    grid: SineGrid,
    /// The fasteners' windows on the grid, one row per fastener.
    fasteners: GridRows,
    /// Largest difference between the grid's maps and the exact point sums, measured when
    /// built: fasteners (relative to the rail mode amplitude) and slab–support coupling
    /// (relative to its largest entry).
    grid_error: (f64, f64),
    kf: f64,
    cf: f64,
    /// Each slab's fastener and slab blocks, four slabs per pass.
    slabs: SlabBlocks,
    support_dof0: usize,
    nsup: usize,
    /// Support block: diagonal (bending + subgrade) and the mortar's part.
    sup_k_diag: Vec<f64>,
    sup_c_diag: Vec<f64>,
    sup_k_mortar: ShiftedLowRank,
    /// Common damping-to-stiffness ratio of every mortar spring, if they share one
    /// (`C = α K` for the mortar, so `K u + C v = K (u + α v)`).
    mortar_alpha: Option<f64>,
    /// Slab–support stiffness of every slab on the grid (rows: the slab coordinates nr..sd),
    /// and the damping where it is not proportional.
    mortar_k: GridRows,
    mortar_c: Option<GridRows>,
    sup_c_mortar: Option<ShiftedLowRank>,
    /// The slab joints' springs (few: two per joint), each applied as a rank-one term.
    joints: Vec<ModalSpring>,
}

/// The work space of one user of a [`StructuredTrack`] ([`StructuredTrack::scratch`]).
#[derive(Debug, Clone)]
pub struct StructuredScratch {
    /// Two track vectors: each layer's input to the grid and to the slab blocks.
    comb: Vec<f64>,
    grid: GridScratch,
    /// The slabs' share of each fastener force, then the whole force.
    fastener_force: Vec<f64>,
    /// Node values of the rail's and the support's inputs, and of the support velocity where
    /// the mortar damping is not proportional.
    nodes: [Vec<f64>; 3],
    /// Node accumulators of the forces on the rail and on the support.
    node_forces: [Vec<f64>; 2],
    /// The slab blocks' lanes.
    slabs: Vec<[f64; 4]>,
    /// The projections of the support block's low-rank corrections (stiffness, damping).
    proj: [Vec<f64>; 2],
}

/// Common ratio c/k of a set of springs, if every spring has it (to 1e-12 relative).
fn proportional_ratio(pairs: impl Iterator<Item = (f64, f64)>) -> Option<f64> {
    let mut ratio: Option<f64> = None;
    for (k, c) in pairs {
        if k == 0.0 {
            if c == 0.0 {
                continue;
            }
            return None;
        }
        let r = c / k;
        match ratio {
            None => ratio = Some(r),
            Some(r0) if (r - r0).abs() <= 1e-12 * r0.abs().max(r.abs()) => {}
            Some(_) => return None,
        }
    }
    Some(ratio.unwrap_or(0.0))
}

/// Largest difference, relative to the amplitude, between the rail mode values each fastener's
/// window stands for and the exact `a sin(jπx/l)`.
fn fastener_error(grid: &SineGrid, fasteners: &GridRows, t: &TrackModel) -> f64 {
    let a = t.rail.amplitude();
    let mut exact = vec![0.0; t.rail.count];
    let mut worst = 0.0f64;
    fasteners.each_represented(grid, 0, |i, row| {
        t.rail.eval_into(t.fasteners[i].x_m, &mut exact);
        for (p, q) in row.iter().zip(&exact) {
            worst = worst.max((p - q).abs() / a);
        }
    });
    worst
}

/// Largest difference, relative to the largest entry, between the slab–support block the grid
/// rows stand for and the assembled one in `m` (rows nr.., columns sd..).
fn coupling_error(grid: &SineGrid, rows: &GridRows, m: &DMatrix<f64>, nr: usize, sd: usize) -> f64 {
    let nsup = m.nrows() - sd;
    let scale = (nr..sd)
        .flat_map(|i| (sd..sd + nsup).map(move |j| (i, j)))
        .fold(0.0f64, |a, e| a.max(m[e].abs()));
    if scale == 0.0 {
        return 0.0;
    }
    let mut worst = 0.0f64;
    rows.each_represented(grid, 1, |r, row| {
        for (j, v) in row.iter().enumerate() {
            worst = worst.max((v - m[(nr + r, sd + j)]).abs() / scale);
        }
    });
    worst
}

impl StructuredTrack {
    /// Builds the structured evaluation of an assembled track; refuses a track whose point sums
    /// its sine grid does not reproduce to 1e-10 (see [`grid_error`](Self::grid_error)): entry
    /// by entry with the dense matrices, by probes without them ([`probed_error`], a root mean
    /// square that can pass a grid whose largest entry errors are a few times above that).
    pub fn new(t: &TrackModel) -> Result<Self> {
        // The fasteners do not reach the support, so K and C give the slab–support and support
        // blocks as they are; the rail's own terms are its bending, and each slab's come from
        // its diagonal and its mortar blocks.
        let (k0, c0) = (&t.stiffness, &t.damping);
        let dense = t.has_dense();
        let nr = t.rail.count;
        let (diag_k, diag_c) = t.modal_diagonal();
        let rail_k_diag = diag_k[..nr].to_vec();
        let rail_c_diag = diag_c[..nr].to_vec();
        let nf = t.fasteners.len();
        let nsup = t.support.as_ref().map_or(0, |s| s.count);
        let sd = t.support_dof0;
        let sup_amplitude = t.support.as_ref().map_or(0.0, |s| {
            assert!(
                s.length_m.to_bits() == t.rail.length_m.to_bits(),
                "the track model gives rail and support one length"
            );
            s.amplitude()
        });
        let fastener_x: Vec<f64> = t.fasteners.iter().map(|f| f.x_m).collect();
        assert!(
            fastener_x.windows(2).all(|p| p[0] <= p[1]),
            "the track model lays fasteners in order along the track"
        );
        let all_points = t.mortar_points.iter().flatten();
        let mortar_alpha =
            proportional_ratio(all_points.map(|p| (p.stiffness_n_per_m, p.damping_n_s_per_m)));
        // The slabs' diagonal (bending, traditional mortar) stays with the diagonal terms; the
        // per-slab blocks keep the mortar springs' part.
        let (slab_k_diag, slab_c_diag) = (
            diag_k[nr..t.support_dof0].to_vec(),
            diag_c[nr..t.support_dof0].to_vec(),
        );
        let slabs: Vec<SlabBlock> = t
            .slabs
            .iter()
            .enumerate()
            .map(|(si, s)| {
                let (d0, ns) = (s.dof0, s.modes.count());
                let mine: Vec<usize> = (0..nf).filter(|&i| t.fasteners[i].slab == si).collect();
                let fasteners = mine.first().map_or(0..0, |&a| a..a + mine.len());
                assert!(
                    mine.iter().copied().eq(fasteners.clone()),
                    "the track model assigns fasteners to slabs in order along the track"
                );
                let mut w = vec![0.0; ns];
                let mut minus_at_fasteners = Vec::with_capacity(ns * mine.len());
                for i in fasteners.clone() {
                    s.modes.eval_into(t.fasteners[i].x_m - s.start_m, &mut w);
                    minus_at_fasteners.extend(w.iter().map(|v| -v));
                }
                let row_major =
                    |m: &DMatrix<f64>| (0..ns * ns).map(|e| m[(e / ns, e % ns)]).collect();
                let [mortar_k, mortar_c] = &t.slab_mortar[si];
                SlabBlock {
                    dof0: d0,
                    modes: ns,
                    fasteners,
                    minus_at_fasteners,
                    stiffness: row_major(mortar_k),
                    damping: mortar_alpha.is_none().then(|| row_major(mortar_c)),
                }
            })
            .collect();
        // `SlabBlocks::share` writes every fastener's force afresh each step, so every fastener
        // must belong to one slab's range.
        assert_eq!(
            slabs.iter().map(|b| b.fasteners.len()).sum::<usize>(),
            nf,
            "the track model ties every fastener to one slab"
        );
        let slabs = SlabBlocks::new(&slabs);
        // Slab–support coupling on the grid: row (slab coordinate) i of slab s gets
        // −Σ_p k_p φ_i(ξ_p) ψ(x_p − x_m) over the slab's mortar points p (K = Σ k b bᵀ with
        // b = slab modes minus support modes).
        let mortar_rows =
            |grid: &SineGrid, weight: &dyn Fn(&crate::model::mortar::MortarPoint) -> f64| {
                let mut rows = GridRows::default();
                if nsup == 0 {
                    return rows;
                }
                // Slab mode values at the points, kept while consecutive slabs share the layout
                // (slab length, mode count, point offsets: every full slab), as in the assembly.
                let mut cached: Option<(usize, Vec<f64>)> = None;
                for (si, (s, points)) in t.slabs.iter().zip(&t.mortar_points).enumerate() {
                    let (Some(lo), Some(hi)) = (points.first(), points.last()) else {
                        continue;
                    };
                    let ns = s.modes.count();
                    let same_layout = |c: usize| {
                        same_mortar_layout(
                            (&t.slabs[c].modes, &t.mortar_points[c]),
                            (&s.modes, points),
                        )
                    };
                    if !cached.as_ref().is_some_and(|(c, _)| same_layout(*c)) {
                        let mut values = vec![0.0; ns * points.len()];
                        for (p, v) in points.iter().zip(values.chunks_mut(ns)) {
                            s.modes.eval_into(p.offset_m, v);
                        }
                        cached = Some((si, values));
                    }
                    let values = &cached.as_ref().expect("filled above").1;
                    let band = rows.add_band(grid, s.dof0 - nr, ns, lo.x_m, hi.x_m);
                    rows.add_points(grid, band, points.len(), |i, phi| {
                        let (p, v) = (&points[i], &values[i * ns..(i + 1) * ns]);
                        let kp = weight(p);
                        for (f, x) in phi.iter_mut().zip(v) {
                            *f = -kp * x;
                        }
                        p.x_m
                    });
                }
                rows
            };
        // The grid and everything read through it, at the smallest oversampling whose maps
        // reproduce the exact point sums: the operator is held to 1e-9 of the forces, and the
        // maps measure ~1e-11 at the smallest oversampling on the paper's track, but more on a
        // long, finely resolved one (1.7e-10 with 1 000 rail modes on 200 m, the default
        // numerics there), which a larger oversampling (a shorter window) brings back down.
        let build = |oversampling: f64| {
            let grid = SineGrid::with_oversampling(
                t.rail.length_m,
                [(t.rail.amplitude(), nr), (sup_amplitude, nsup)],
                oversampling,
            );
            // Eight fasteners to a band: their windows span about 32 nodes together.
            let fasteners = GridRows::points(&grid, &fastener_x, 8);
            let mortar_k = mortar_rows(&grid, &|p| p.stiffness_n_per_m);
            let mortar_c = match mortar_alpha {
                Some(_) => None,
                None => Some(mortar_rows(&grid, &|p| p.damping_n_s_per_m)),
            };
            // With the dense matrices, every map entry against them (one FFT per row); without,
            // the maps' products with probes against the exact point sums.
            let coupling = |(b, rows): (usize, &GridRows)| {
                if dense {
                    coupling_error(&grid, rows, [k0, c0][b], nr, sd)
                } else {
                    t.coupling_probes
                        .iter()
                        .map(|p| {
                            probed_error(&grid, rows, 1, &p.support, &p.products[b], p.scale[b])
                        })
                        .fold(0.0, f64::max)
                }
            };
            let grid_error = (
                if dense {
                    fastener_error(&grid, &fasteners, t)
                } else {
                    probed_fastener_error(&grid, &fasteners, t)
                },
                [Some(&mortar_k), mortar_c.as_ref()]
                    .into_iter()
                    .enumerate()
                    .filter_map(|(b, rows)| Some((b, rows?)))
                    .map(coupling)
                    .fold(0.0, f64::max),
            );
            (grid, fasteners, mortar_k, mortar_c, grid_error)
        };
        let represented = |e: (f64, f64)| e.0 <= GRID_TOLERANCE && e.1 <= GRID_TOLERANCE;
        let mut built = build(MIN_OVERSAMPLING);
        for oversampling in [2.0, 4.0] {
            if represented(built.4) {
                break;
            }
            built = build(oversampling);
        }
        let (grid, fasteners, mortar_k, mortar_c, grid_error) = built;
        if !represented(grid_error) {
            let worst = grid_error.0.max(grid_error.1);
            return Err(Error::invalid(
                "run.track_operator",
                "structured",
                format!(
                    "the structured operator's sine grid reproduces this track's point sums only \
                     to {worst:.1e} ({GRID_TOLERANCE:.0e} is required) even at an oversampling \
                     of 4: run it with \"dense\" (or \"direct\"), and please report the track"
                ),
            ));
        }
        // Support block: bending and subgrade on the diagonal, the mortar as identity plus a
        // low-rank correction.
        let (sup_k_diag, sup_c_diag) = (diag_k[sd..].to_vec(), diag_c[sd..].to_vec());
        let mortar_part = |m: &DMatrix<f64>, base: &[f64]| {
            let block = DMatrix::from_fn(nsup, nsup, |i, j| {
                m[(sd + i, sd + j)] - if i == j { base[i] } else { 0.0 }
            });
            ShiftedLowRank::new(block)
        };
        // Without the dense matrices, from the mortar points' cosine sums.
        let part = |b: usize| {
            if dense {
                mortar_part([k0, c0][b], [&sup_k_diag, &sup_c_diag][b])
            } else if nsup == 0 {
                ShiftedLowRank::new(DMatrix::zeros(0, 0))
            } else {
                let h = 0.5 * sup_amplitude * sup_amplitude;
                ShiftedLowRank::from_gram(&SineGram::new(h, &t.support_mortar_sums[b], nsup))
            }
        };
        let sup_k_mortar = part(0);
        let sup_c_mortar = match mortar_alpha {
            Some(_) => None,
            None => Some(part(1)),
        };
        Ok(StructuredTrack {
            n: t.dof(),
            nr,
            rail_k_diag,
            rail_c_diag,
            slab_k_diag,
            slab_c_diag,
            grid,
            fasteners,
            grid_error,
            kf: t.fastener_kc.0,
            cf: t.fastener_kc.1,
            slabs,
            support_dof0: sd,
            nsup,
            sup_k_diag,
            sup_c_diag,
            sup_k_mortar,
            mortar_alpha,
            mortar_k,
            mortar_c,
            sup_c_mortar,
            joints: t.joint_springs(),
        })
    }

    /// Largest measured difference of the grid's maps from the exact point sums: fasteners
    /// (relative to the rail mode amplitude) and slab–support coupling (relative to its
    /// largest entry); entry by entry with the dense matrices, else by probes (a root mean
    /// square per row, see [`probed_error`]).
    pub fn grid_error(&self) -> (f64, f64) {
        self.grid_error
    }

    /// The grid: intervals over the track (its FFT has twice as many points) and nodes per
    /// window.
    pub fn grid_shape(&self) -> (usize, usize) {
        (self.grid.intervals(), self.grid.width())
    }

    /// Eigenpairs kept in the support block's mortar part (stiffness, damping if not
    /// proportional) out of the support mode count: the size of its low-rank correction.
    pub fn support_mortar_rank(&self) -> (usize, Option<usize>, usize) {
        (
            self.sup_k_mortar.rank(),
            self.sup_c_mortar.as_ref().map(|c| c.rank()),
            self.nsup,
        )
    }

    /// A work space for [`apply`](Self::apply).
    pub fn scratch(&self) -> StructuredScratch {
        let nodes = || vec![0.0; self.grid.padded_len()];
        let rank = |m: Option<&ShiftedLowRank>| vec![0.0; m.map_or(0, |m| m.rank())];
        StructuredScratch {
            comb: vec![0.0; 2 * self.n],
            grid: self.grid.scratch(),
            fastener_force: vec![0.0; self.fasteners.rows().count()],
            nodes: std::array::from_fn(|_| nodes()),
            node_forces: std::array::from_fn(|_| nodes()),
            slabs: self.slabs.scratch(),
            proj: [
                rank(Some(&self.sup_k_mortar)),
                rank(self.sup_c_mortar.as_ref()),
            ],
        }
    }

    /// `out = K u + C v`, working in `w` (from [`scratch`](Self::scratch)).
    pub fn apply(&self, u: &[f64], v: &[f64], out: &mut [f64], w: &mut StructuredScratch) {
        crate::numerics::kernels::wide(
            #[inline(always)]
            || self.apply_body(u, v, out, w),
        )
    }

    #[inline(always)]
    fn apply_body(&self, u: &[f64], v: &[f64], out: &mut [f64], w: &mut StructuredScratch) {
        let (n, nr, sd, nsup) = (self.n, self.nr, self.support_dof0, self.nsup);
        let (comb, comb2) = w.comb[..2 * n].split_at_mut(n);
        // Diagonal terms of rail, slabs and support (bending, traditional mortar, subgrade),
        // and in the same pass each layer's input to the grid: the fastener combination
        // k z + c ż of rail and slabs, the support's mortar input (u + α u̇ where the mortar
        // damping is proportional, else u, with u̇ on its own).
        let diag = |k: &[f64],
                    c: &[f64],
                    (u, v): (&[f64], &[f64]),
                    out: &mut [f64],
                    (a, b): (f64, f64),
                    input: &mut [f64]| {
            for (((o, x), (k, c)), (u, v)) in out
                .iter_mut()
                .zip(input.iter_mut())
                .zip(k.iter().zip(c))
                .zip(u.iter().zip(v))
            {
                *o = k * u + c * v;
                *x = a * u + b * v;
            }
        };
        let fastener = (self.kf, self.cf);
        let (us, vs) = (&u[nr..sd], &v[nr..sd]);
        let (uf, vf) = (&u[sd..], &v[sd..]);
        diag(
            &self.rail_k_diag,
            &self.rail_c_diag,
            (u, v),
            &mut out[..nr],
            fastener,
            &mut comb[..nr],
        );
        diag(
            &self.slab_k_diag,
            &self.slab_c_diag,
            (us, vs),
            &mut out[nr..sd],
            fastener,
            &mut comb[nr..sd],
        );
        let alpha = self.mortar_alpha;
        let support_input = (1.0, alpha.unwrap_or(0.0));
        diag(
            &self.sup_k_diag,
            &self.sup_c_diag,
            (uf, vf),
            &mut out[sd..],
            support_input,
            &mut comb2[..nsup],
        );
        let mortar_input = |u: &[f64], v: &[f64], x: &mut [f64]| match alpha {
            Some(a) => {
                for (x, (u, v)) in x.iter_mut().zip(u.iter().zip(v)) {
                    *x = u + a * v;
                }
            }
            None => x.copy_from_slice(u),
        };
        let [g_rail, g_sup, g_sup_v] = &mut w.nodes;
        self.grid
            .node_values(&mut w.grid, [&comb[..nr], &comb2[..nsup]], [g_rail, g_sup]);
        if alpha.is_none() {
            // The support velocity alone (series 1); series 0 is empty and its output lands in
            // the rail's force accumulator, which is cleared before it is used.
            let unused = &mut w.node_forces[0];
            self.grid
                .node_values(&mut w.grid, [&[], vf], [unused, g_sup_v]);
        }
        // Fastener forces F = k (z_r − z_s) + c (ż_r − ż_s): the slabs' part per slab, then
        // band by band the rail's part from the grid and the forces spread onto the rail's
        // nodes, then their reaction on the slabs.
        let f = &mut w.fastener_force;
        self.slabs.share(&mut w.slabs, comb, f);
        let [acc_rail, acc_sup] = &mut w.node_forces;
        acc_rail.iter_mut().for_each(|x| *x = 0.0);
        acc_sup.iter_mut().for_each(|x| *x = 0.0);
        self.fasteners.gather_scatter(g_rail, f, acc_rail);
        // The slabs' mortar input replaces their fastener combination (used above).
        mortar_input(us, vs, &mut comb[nr..sd]);
        self.slabs.react(&mut w.slabs, comb, v, f, out);
        // Slab–support coupling: each slab's rows read the support's nodes under the slab and
        // spread the slab's mortar input onto them, one pass for both directions.
        if nsup > 0 {
            let (os, xs) = (&mut out[nr..sd], &comb[nr..sd]);
            self.mortar_k.sweep(g_sup, os, xs, acc_sup);
            if let Some(c) = &self.mortar_c {
                c.sweep(g_sup_v, os, vs, acc_sup);
            }
        }
        let (out_rail, out_sup) = out.split_at_mut(sd);
        self.grid.project_add(
            &mut w.grid,
            [&w.node_forces[0], &w.node_forces[1]],
            [&mut out_rail[..nr], out_sup],
        );
        // The mortar's part of the support block.
        if nsup > 0 {
            let [proj_k, proj_c] = &mut w.proj;
            match (alpha, &self.sup_c_mortar) {
                (Some(_), _) => self.sup_k_mortar.mul_add(&comb2[..nsup], out_sup, proj_k),
                (None, Some(c)) => {
                    self.sup_k_mortar.mul_add(uf, out_sup, proj_k);
                    c.mul_add(vf, out_sup, proj_c);
                }
                (None, None) => unreachable!("damping block present when not proportional"),
            }
        }
        for j in &self.joints {
            j.apply(u, v, out);
        }
    }
}

/// The paper's equations evaluated literally: modal bending terms plus every fastener and every
/// mortar spring summed over all modes at every step (eqs. 3, 13, 14).
#[derive(Debug, Clone)]
pub struct DirectTrack {
    diag_k: Vec<f64>,
    diag_c: Vec<f64>,
    springs: Vec<ModalSpring>,
}

impl DirectTrack {
    /// Builds the per-spring evaluation from the track's layout (not from its matrices).
    pub fn new(t: &TrackModel) -> Self {
        let (diag_k, diag_c) = t.modal_diagonal();
        let mut springs = Vec::new();
        let slab_values = |s: usize, x: f64| {
            let sl = &t.slabs[s];
            let mut w = vec![0.0; sl.modes.count()];
            sl.modes.eval_into(x - sl.start_m, &mut w);
            (sl.dof0, w)
        };
        for (si, points) in t.mortar_points.iter().enumerate() {
            for p in points {
                springs.push(ModalSpring {
                    upper: slab_values(si, p.x_m),
                    lower: t
                        .support
                        .as_ref()
                        .map(|sup| (t.support_dof0, sup.eval(p.x_m))),
                    k: p.stiffness_n_per_m,
                    c: p.damping_n_s_per_m,
                });
            }
        }
        for f in &t.fasteners {
            springs.push(ModalSpring {
                upper: (0, t.rail.eval(f.x_m)),
                lower: Some(slab_values(f.slab, f.x_m)),
                k: t.fastener_kc.0,
                c: t.fastener_kc.1,
            });
        }
        springs.extend(t.joint_springs());
        DirectTrack {
            diag_k,
            diag_c,
            springs,
        }
    }

    /// `out = K u + C v`, spring by spring.
    pub fn apply(&self, u: &[f64], v: &[f64], out: &mut [f64]) {
        for i in 0..out.len() {
            out[i] = self.diag_k[i] * u[i] + self.diag_c[i] * v[i];
        }
        for s in &self.springs {
            s.apply(u, v, out);
        }
    }
}

/// The work space of [`TrackForces::apply`] (only the structured operator needs one).
#[derive(Debug, Clone)]
pub struct TrackScratch(Option<Box<StructuredScratch>>);

/// The track's internal forces, evaluated by the chosen method. Read only once built.
#[derive(Debug, Clone)]
pub enum TrackForces {
    /// See [`StructuredTrack`].
    Structured(Box<StructuredTrack>),
    /// Dense assembled K and C.
    Dense(DMatrix<f64>, DMatrix<f64>),
    /// See [`DirectTrack`].
    Direct(DirectTrack),
}

impl TrackForces {
    /// Prepares the evaluation of `kind` for a track (see [`StructuredTrack::new`] for when the
    /// structured one is refused).
    pub fn new(kind: TrackOperator, t: &TrackModel) -> Result<Self> {
        if t.rail_rotation_dof0.is_some() && kind != TrackOperator::Dense {
            return Err(Error::invalid(
                "run.track_operator",
                format!("{kind:?}").to_lowercase(),
                "the Timoshenko rail (track.rail.beam = \"timoshenko\") is evaluated only by \
                 the dense operator: set run.track_operator = \"dense\"",
            ));
        }
        if !t.has_dense() && kind == TrackOperator::Dense {
            return Err(Error::invalid(
                "run.track_operator",
                format!("{kind:?}").to_lowercase(),
                format!(
                    "this track was assembled for the structured operator, without its dense \
                     matrices (above {DENSE_ASSEMBLY_DOF} coordinates); prepare the run again \
                     with run.track_operator = \"dense\" to assemble them"
                ),
            ));
        }
        Ok(match kind {
            TrackOperator::Structured => {
                TrackForces::Structured(Box::new(StructuredTrack::new(t)?))
            }
            TrackOperator::Dense => TrackForces::Dense(t.stiffness.clone(), t.damping.clone()),
            TrackOperator::Direct => TrackForces::Direct(DirectTrack::new(t)),
        })
    }

    /// A work space for [`apply`](Self::apply): each user of the (read-only) operator has its
    /// own, so a prepared operator is shared by reference between runs.
    pub fn scratch(&self) -> TrackScratch {
        TrackScratch(match self {
            TrackForces::Structured(s) => Some(Box::new(s.scratch())),
            TrackForces::Dense(..) | TrackForces::Direct(_) => None,
        })
    }

    /// `out = K u + C v`, working in `scratch` (from [`scratch`](Self::scratch) of this
    /// operator).
    ///
    /// # Panics
    /// If `scratch` comes from another kind of operator.
    pub fn apply(&self, u: &[f64], v: &[f64], out: &mut [f64], scratch: &mut TrackScratch) {
        match self {
            TrackForces::Structured(s) => {
                let w = scratch.0.as_mut();
                s.apply(u, v, out, w.expect("a scratch of the structured operator"))
            }
            TrackForces::Dense(k, c) => {
                let n = out.len();
                let mut o = DVectorViewMut::from_slice(out, n);
                o.gemv(1.0, k, &DVectorView::from_slice(u, n), 0.0);
                o.gemv(1.0, c, &DVectorView::from_slice(v, n), 1.0);
            }
            TrackForces::Direct(d) => d.apply(u, v, out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `σ I + U diag(d) Uᵀ` with U the orthonormal columns of a seeded random n × r block, and
    /// its exact product with x (from U and d, not from the matrix).
    fn shifted(n: usize, d: &[f64], sigma: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut uniform = seeded_uniform(7);
        let g = DMatrix::from_fn(n, d.len(), |_, _| uniform());
        let u = g.qr().q();
        let a = DMatrix::identity(n, n) * sigma
            + &u * DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(d)) * u.transpose();
        (a, u)
    }

    #[test]
    fn subspace_decomposition_reproduces_identity_plus_low_rank() {
        // n = 600 > DENSE_MAX, rank 40 with outliers on both sides of σ over nine decades
        // (down to 1e-9 σ, four decades above the 1e-13 truncation): the subspace must find
        // exactly the 40 (its doubling reaches b = 64 ≥ 40) and the products must match the
        // exact ones (built from U and d) to 1e-12 of the scale, the acceptance bound; the
        // rounding of the products themselves is ~√n ε ≈ 5e-15.
        let (n, sigma) = (600, 3.0e7);
        let d: Vec<f64> = (0..40)
            .map(|i| {
                let m = sigma * 10f64.powf(-(i as f64) * 9.0 / 39.0);
                if i % 3 == 0 {
                    -0.5 * m
                } else {
                    m
                }
            })
            .collect();
        let (a, u) = shifted(n, &d, sigma);
        let low = ShiftedLowRank::from_subspace(n, &|x| &a * x, a[(0, 0)]).expect("rank 40 < n/4");
        assert_eq!(low.rank(), 40, "every outlier kept, none of the σ cluster");
        assert!(
            (low.shift - sigma).abs() <= 1e-13 * sigma,
            "σ = {}",
            low.shift
        );
        let scale = sigma * 1.5;
        for k in 0..3 {
            let x: Vec<f64> = (0..n).map(|i| ((i * (7 + k)) % 13) as f64 - 6.0).collect();
            let xv = nalgebra::DVector::from_column_slice(&x);
            let ut_x = u.transpose() * &xv;
            let exact =
                &xv * sigma + &u * ut_x.component_mul(&nalgebra::DVector::from_column_slice(&d));
            let mut got = vec![0.0; n];
            low.mul_add(&x, &mut got, &mut vec![0.0; low.rank()]);
            let err = (nalgebra::DVector::from_vec(got) - exact).norm();
            assert!(err <= 1e-12 * scale * xv.norm(), "probe {k}: {err:e}");
        }
        // The full decomposition keeps the same pairs.
        assert_eq!(ShiftedLowRank::new(a).rank(), 40);
    }

    #[test]
    fn sine_gram_products_by_fft_equal_the_formed_block() {
        // The convolution of the even sums with the odd extension, two columns per transform
        // (an odd count leaves one alone), against the block formed entry by entry from the
        // definition: the same terms in another order, so rounding of the transform's size
        // (~ log₂ L · ε of the largest sum: 1e-14).
        for n in [1, 2, 37, 600] {
            let mut uniform = seeded_uniform(n as u64);
            let sums: Vec<f64> = (0..=2 * n).map(|_| uniform()).collect();
            let g = SineGram::new(0.7, &sums, n);
            let x = DMatrix::from_fn(n, 3, |_, _| uniform());
            let want = g.dense() * &x;
            let got = g.mul(&x);
            let scale = 0.7 * sums.iter().fold(0.0f64, |a, v| a.max(v.abs())) * n as f64;
            let err = (&got - &want).amax();
            assert!(err <= 1e-14 * scale, "n = {n}: {err:e} of {scale:e}");
        }
    }

    /// How much the probes' measure ([`probed_fastener_error`], what a track above the dense
    /// size is checked by) sees of the entry-by-entry one ([`fastener_error`], the dense
    /// path's), on the same grids: 200 m at 1 000 rail modes (the default numerics there),
    /// whose smallest oversampling misses the tolerance entry by entry, at the three
    /// oversamplings the construction tries. A probe's row error is about the root mean square
    /// of the row's entries' errors, so it stays below the largest (asserted). Measured: at
    /// σ = 1.25 1.67e-10 entry by entry against 3.4e-12 probed (a ratio of 0.020, so the
    /// probes would pass this grid the dense path refuses), at 2 and 4 about 7e-13 and 9e-13
    /// against 6e-13 (the rounding floor, ratios 0.65–0.85). Held to a ratio of at least 0.01:
    /// the probes then refuse every grid that misses the exact values by 100 times the
    /// tolerance entry by entry, and a weaker probe (fewer, or fewer modes) fails here.
    #[test]
    fn the_probed_fastener_error_sees_the_entrywise_one() {
        let v = serde_json::json!({ "track": { "length_m": 200 } });
        let p = crate::RunParams::from_overrides(v, "test").expect("valid test parameters");
        let counts = crate::model::track::ModeCounts {
            rail: 1000,
            slab: 10,
            support: 600,
        };
        let t = TrackModel::assemble(&p.track, counts, 0.05).expect("assembled");
        let amplitudes = [
            (t.rail.amplitude(), t.rail.count),
            (t.support.as_ref().expect("support").amplitude(), 600),
        ];
        let xs: Vec<f64> = t.fasteners.iter().map(|f| f.x_m).collect();
        let mut worst_ratio = f64::INFINITY;
        let mut refused = false;
        for sigma in [MIN_OVERSAMPLING, 2.0, 4.0] {
            let grid = SineGrid::with_oversampling(t.rail.length_m, amplitudes, sigma);
            let rows = GridRows::points(&grid, &xs, 8);
            let entry = fastener_error(&grid, &rows, &t);
            let probed = probed_fastener_error(&grid, &rows, &t);
            eprintln!("oversampling {sigma}: entry by entry {entry:.3e}, probed {probed:.3e}");
            refused |= entry > GRID_TOLERANCE;
            worst_ratio = worst_ratio.min(probed / entry);
            assert!(
                probed <= entry,
                "σ {sigma}: probed {probed:e} above {entry:e}"
            );
        }
        assert!(
            refused,
            "the smallest oversampling misses the tolerance entry by entry"
        );
        assert!(
            worst_ratio >= 0.01,
            "the probes see {worst_ratio:.3} of the error"
        );
    }

    #[test]
    fn fastener_sums_in_lanes_are_the_sequential_ones_to_the_bit() {
        // The probes' exact fastener sums, four fasteners' mode values at a time and their sums
        // side by side, against each fastener's `eval_into` and a plain sequential `sum`: the
        // same values and additions in the same order, so equal to the bit, for mode counts
        // that are and are not multiples of four and fastener counts with a short last group.
        use crate::model::beam::SineModes;
        use crate::model::track::FastenerSite;
        for (l, modes, count) in [(100.0, 500usize, 153usize), (20.0, 37, 30), (7.0, 3, 1)] {
            let rail = SineModes::new(l, 60.64, 6.625e6, modes);
            let fasteners: Vec<FastenerSite> = (0..count)
                .map(|i| FastenerSite {
                    x_m: (i as f64 + 0.5) * l / count as f64,
                    slab: 0,
                })
                .collect();
            let mut uniform = seeded_uniform(3);
            let probes: Vec<Vec<f64>> = (0..2)
                .map(|_| (0..modes).map(|_| uniform()).collect())
                .collect();
            let got = exact_fastener_sums(&rail, &fasteners, &probes);
            let mut values = vec![0.0; modes];
            for (z, got) in probes.iter().zip(&got) {
                assert_eq!(got.len(), count);
                for (f, g) in fasteners.iter().zip(got) {
                    rail.eval_into(f.x_m, &mut values);
                    let want: f64 = values.iter().zip(z).map(|(v, z)| v * z).sum();
                    assert_eq!(g.to_bits(), want.to_bits(), "x = {}", f.x_m);
                }
            }
        }
    }

    #[test]
    fn sine_gram_off_norm_is_the_entrywise_fold_to_the_bit() {
        // ‖G − σ I‖_F by columns side by side against the fold it replaces (per column over
        // i from 0.0, then `sum` over the columns): the same additions per column and the
        // same order over them, so equal to the bit, for sizes that are and are not multiples
        // of the chain count.
        for n in [1, 7, 8, 603] {
            let mut uniform = seeded_uniform(n as u64 + 11);
            let sums: Vec<f64> = (0..=2 * n).map(|_| 1e9 * uniform()).collect();
            let g = SineGram::new(0.37, &sums, n);
            let sigma = g.entry(n / 2, n / 2);
            let want = (0..n)
                .map(|j| {
                    (0..n)
                        .map(|i| g.entry(i, j) - if i == j { sigma } else { 0.0 })
                        .fold(0.0, |a, v| a + v * v)
                })
                .sum::<f64>()
                .sqrt();
            assert_eq!(g.off_norm(sigma).to_bits(), want.to_bits(), "n = {n}");
        }
    }

    #[test]
    fn subspace_decomposition_gives_up_above_a_quarter_rank() {
        // Rank 200 of n = 600: past n/4 the subspace would cost as much as the full
        // decomposition, so it declines and `new` decomposes in full (and keeps all 200).
        let (n, sigma) = (600, 1.0);
        let d: Vec<f64> = (0..200).map(|i| 0.1 + i as f64 * 1e-3).collect();
        let (a, _) = shifted(n, &d, sigma);
        assert!(ShiftedLowRank::from_subspace(n, &|x| &a * x, sigma).is_none());
        assert_eq!(ShiftedLowRank::new(a).rank(), 200);
    }
}
