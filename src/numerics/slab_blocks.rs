//! The small per-slab blocks of the track operator, four slabs at a time in vector lanes.
//!
//! Every slab has its own few modes (10 by default) and its own fasteners (10 on a 6.45 m
//! slab), so each step does, per slab, three or four products of about 10 × 10: the slab's
//! share of the fastener forces, their reaction on the slab, and the slab's mortar block
//! (stiffness, and damping where it is not proportional; the caller keeps the slab's diagonal:
//! bending, traditional mortar).
//! Done slab by slab, such short products are bound by loop overhead and latency (about 5 µs a
//! step for 16 slabs). Here four slabs share one pass: entry (i, j) of slabs s..s+4 is one
//! 4-lane value, so every multiply-add serves four slabs and the products run at the vector
//! units' throughput. Slabs with fewer modes or fasteners (a cut last slab) are padded with
//! zeros, which changes no sum.

use crate::numerics::kernels::{Kernels, SLAB_CHUNK};

/// The blocks of up to four slabs, interleaved by slab and stored column by column (see
/// [`Kernels::slab_lanes`]).
#[derive(Debug, Clone)]
struct Group {
    /// Per lane: (first coordinate, modes, first fastener, fasteners); `None` for a padding
    /// lane.
    lanes: [Option<(usize, usize, usize, usize)>; 4],
    /// Modes and fasteners of the group: the largest over its slabs, rounded up to a multiple
    /// of [`SLAB_CHUNK`].
    modes: usize,
    fasteners: usize,
    /// `−S` (slab mode values at the fasteners, negated) by columns, `[j][k]`; `−S` by rows,
    /// `[k][i]`; the mortar's stiffness and damping blocks by columns, `[j][i]` (the damping
    /// empty where it is proportional).
    blocks: [Vec<[f64; 4]>; 4],
}

/// One slab's blocks, as [`SlabBlocks::new`] takes them.
#[derive(Debug, Clone)]
pub struct SlabBlock {
    /// Index of the slab's first coordinate in the track's coordinate vector.
    pub dof0: usize,
    /// Number of the slab's modes.
    pub modes: usize,
    /// The slab's fasteners: a contiguous range of the track's fasteners.
    pub fasteners: std::ops::Range<usize>,
    /// Minus the slab's mode values at each of its fasteners (fastener × mode, row-major).
    pub minus_at_fasteners: Vec<f64>,
    /// The mortar's stiffness (N/m) block on the slab, modes × modes, row-major.
    pub stiffness: Vec<f64>,
    /// The mortar's damping (N s/m) block likewise; `None` where it is proportional to the
    /// stiffness (the caller folds it into the displacement).
    pub damping: Option<Vec<f64>>,
}

/// The per-slab blocks of every slab of the track. Read only: [`share`](Self::share) and
/// [`react`](Self::react) work in the caller's [`scratch`](Self::scratch).
#[derive(Debug, Clone)]
pub struct SlabBlocks {
    groups: Vec<Group>,
    /// Length of the work space of one group (inputs and outputs in lanes).
    work_len: usize,
}

impl SlabBlocks {
    /// Groups the slabs four by four, in track order.
    pub fn new(slabs: &[SlabBlock]) -> Self {
        let mut groups = Vec::new();
        let mut longest = 0;
        let pad = |n: usize| n.div_ceil(SLAB_CHUNK) * SLAB_CHUNK;
        for chunk in slabs.chunks(4) {
            let modes_of = |b: &SlabBlock| b.modes;
            let modes = pad(chunk.iter().map(modes_of).max().unwrap_or(0));
            let fasteners = pad(chunk.iter().map(|b| b.fasteners.len()).max().unwrap_or(0));
            let lanes = std::array::from_fn(|l| {
                chunk
                    .get(l)
                    .map(|b| (b.dof0, modes_of(b), b.fasteners.start, b.fasteners.len()))
            });
            // Entry (r, c) of each slab's block (r < rows, c < cols of that slab) at
            // `[c * stride + r]` of the group's block.
            let by_columns =
                |stride: usize,
                 cols: usize,
                 dims: &dyn Fn(&SlabBlock) -> (usize, usize),
                 get: &dyn Fn(&SlabBlock, usize, usize) -> f64| {
                    let mut out = vec![[0.0; 4]; stride * cols];
                    for (l, b) in chunk.iter().enumerate() {
                        let (rows, cols) = dims(b);
                        for r in 0..rows {
                            for c in 0..cols {
                                out[c * stride + r][l] = get(b, r, c);
                            }
                        }
                    }
                    out
                };
            let s_dims = |b: &SlabBlock| (b.fasteners.len(), modes_of(b));
            let st_dims = |b: &SlabBlock| (modes_of(b), b.fasteners.len());
            let square = |b: &SlabBlock| (modes_of(b), modes_of(b));
            let minus_s =
                |b: &SlabBlock, k: usize, j: usize| b.minus_at_fasteners[k * modes_of(b) + j];
            let blocks = [
                by_columns(fasteners, modes, &s_dims, &minus_s),
                by_columns(modes, fasteners, &st_dims, &|b, i, k| minus_s(b, k, i)),
                by_columns(modes, modes, &square, &|b, i, j| {
                    b.stiffness[i * modes_of(b) + j]
                }),
                match chunk[0].damping {
                    None => Vec::new(),
                    Some(_) => by_columns(modes, modes, &square, &|b, i, j| {
                        b.damping.as_ref().map_or(0.0, |d| d[i * modes_of(b) + j])
                    }),
                },
            ];
            longest = longest.max(4 * modes + fasteners);
            groups.push(Group {
                lanes,
                modes,
                fasteners,
                blocks,
            });
        }
        SlabBlocks {
            groups,
            work_len: longest,
        }
    }

    /// A work space for [`share`](Self::share) and [`react`](Self::react).
    pub fn scratch(&self) -> Vec<[f64; 4]> {
        vec![[0.0; 4]; self.work_len]
    }

    /// The slabs' share of the fastener forces: `f[fasteners of s] = −S_s comb_s` for every
    /// slab s, with `comb = k_f u + c_f u̇` (fastener stiffness and damping times the track's
    /// displacement and velocity). The caller then adds the rail's part.
    #[inline]
    pub fn share(&self, work: &mut [[f64; 4]], comb: &[f64], f: &mut [f64]) {
        for g in &self.groups {
            let (m, p) = (g.modes, g.fasteners);
            let (cb, rest) = work.split_at_mut(m);
            let ff = &mut rest[..p];
            for (l, lane) in g.lanes.iter().enumerate() {
                let (d0, ns) = lane.map_or((0, 0), |(d0, ns, _, _)| (d0, ns));
                for (j, c) in cb.iter_mut().enumerate() {
                    c[l] = if j < ns { comb[d0 + j] } else { 0.0 };
                }
            }
            let [st, ..] = &g.blocks;
            Kernels::active().slab_lanes::<true, false>(
                m,
                p,
                [st, &[], &[], &[]],
                cb,
                &[],
                &[],
                ff,
                &mut [],
            );
            for lane in g.lanes.iter().enumerate() {
                let (l, Some((_, _, f0, nf))) = lane else {
                    continue;
                };
                for k in 0..*nf {
                    f[f0 + k] = ff[k][l];
                }
            }
        }
    }

    /// The fastener forces' reaction and the mortar block on every slab s:
    /// `out_s += (−S_s)ᵀ f_s + K_s w_s (+ C_s u̇_s)`, with `w = u + α u̇` where the mortar damping
    /// is proportional (`C = α K`; no damping block), else `w = u`.
    #[inline]
    pub fn react(&self, work: &mut [[f64; 4]], w: &[f64], v: &[f64], f: &[f64], out: &mut [f64]) {
        for g in &self.groups {
            let (m, p) = (g.modes, g.fasteners);
            let (ww, rest) = work.split_at_mut(m);
            let (vv, rest) = rest.split_at_mut(m);
            let (ff, rest) = rest.split_at_mut(p);
            let oo = &mut rest[..m];
            let damped = !g.blocks[3].is_empty();
            for (l, lane) in g.lanes.iter().enumerate() {
                let (d0, ns, f0, nf) = lane.unwrap_or((0, 0, 0, 0));
                for j in 0..m {
                    let inside = j < ns;
                    ww[j][l] = if inside { w[d0 + j] } else { 0.0 };
                    if damped {
                        vv[j][l] = if inside { v[d0 + j] } else { 0.0 };
                    }
                }
                for (k, x) in ff.iter_mut().enumerate() {
                    x[l] = if k < nf { f[f0 + k] } else { 0.0 };
                }
            }
            let [_, sr, kt, ct] = &g.blocks;
            Kernels::active().slab_lanes::<false, true>(
                m,
                p,
                [&[], sr, kt, ct],
                &[],
                ww,
                vv,
                ff,
                oo,
            );
            for lane in g.lanes.iter().enumerate() {
                let (l, Some((d0, ns, _, _))) = lane else {
                    continue;
                };
                for i in 0..*ns {
                    out[d0 + i] += oo[i][l];
                }
            }
        }
    }
}
