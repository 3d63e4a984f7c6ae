//! The small per-slab blocks of the track operator, four slabs at a time in vector lanes.
//!
//! Every slab has its own few modes (10 by default) and its own fasteners (10 on a 6.45 m
//! slab), so each step does, per slab, three products of about 10 × 10: the slab's share of the
//! fastener forces, their reaction on the slab, and the slab's bending and mortar block.
//! Done slab by slab, such short products are bound by loop overhead and latency (about 5 µs a
//! step for 16 slabs). Here four slabs share one pass: entry (i, j) of slabs s..s+4 is one
//! 4-lane value, so every multiply-add serves four slabs and the products run at the vector
//! units' throughput. Slabs with fewer modes or fasteners (a cut last slab) are padded with
//! zeros, which changes no sum.

use crate::kernels::{slab_lanes, SLAB_CHUNK};

/// The blocks of up to four slabs, interleaved by slab and stored column by column (see
/// [`slab_lanes`]).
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
    /// `[k][i]`; the slab–slab stiffness (bending and mortar, no fasteners) and damping by
    /// columns, `[j][i]`.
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
    /// Slab–slab stiffness (N/m) and damping (N s/m) blocks, modes × modes, row-major.
    pub stiffness: Vec<f64>,
    /// See `stiffness`.
    pub damping: Vec<f64>,
}

/// The per-slab blocks of every slab of the track.
#[derive(Debug, Clone)]
pub struct SlabBlocks {
    groups: Vec<Group>,
    /// Work space of one group: inputs and outputs in lanes.
    work: Vec<[f64; 4]>,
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
                by_columns(modes, modes, &square, &|b, i, j| {
                    b.damping[i * modes_of(b) + j]
                }),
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
            work: vec![[0.0; 4]; longest],
        }
    }

    /// For every slab s, with `comb = k_f u + c_f u̇` (fastener stiffness and damping times the
    /// track's displacement and velocity):
    /// - completes the fastener forces `f[fasteners of s] += −S_s comb_s` (the caller has put
    ///   the rail's part there);
    /// - adds the reaction and the slab block: `out_s += (−S_s)ᵀ f_s + K_s u_s + C_s u̇_s`.
    #[inline]
    pub fn apply(&mut self, comb: &[f64], u: &[f64], v: &[f64], f: &mut [f64], out: &mut [f64]) {
        for g in &self.groups {
            let (m, p) = (g.modes, g.fasteners);
            let (cb, rest) = self.work.split_at_mut(m);
            let (uu, rest) = rest.split_at_mut(m);
            let (vv, rest) = rest.split_at_mut(m);
            let (ff, rest) = rest.split_at_mut(p);
            let oo = &mut rest[..m];
            for (l, lane) in g.lanes.iter().enumerate() {
                let Some((d0, ns, f0, nf)) = *lane else {
                    for x in [&mut *cb, &mut *uu, &mut *vv, &mut *ff] {
                        x.iter_mut().for_each(|x| x[l] = 0.0);
                    }
                    continue;
                };
                for j in 0..m {
                    let inside = j < ns;
                    cb[j][l] = if inside { comb[d0 + j] } else { 0.0 };
                    uu[j][l] = if inside { u[d0 + j] } else { 0.0 };
                    vv[j][l] = if inside { v[d0 + j] } else { 0.0 };
                }
                for k in 0..p {
                    ff[k][l] = if k < nf { f[f0 + k] } else { 0.0 };
                }
            }
            let [st, sr, kt, ct] = &g.blocks;
            slab_lanes(m, p, [st, sr, kt, ct], cb, uu, vv, ff, oo);
            for (l, lane) in g.lanes.iter().enumerate() {
                let Some((d0, ns, f0, nf)) = *lane else {
                    continue;
                };
                for k in 0..nf {
                    f[f0 + k] = ff[k][l];
                }
                for i in 0..ns {
                    out[d0 + i] += oo[i][l];
                }
            }
        }
    }
}
