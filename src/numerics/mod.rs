//! Numerical building blocks of the step loop, free of any railway meaning: the dense kernels
//! and their two paths ([`kernels`]), sine series meeting point springs through a uniform grid
//! ([`sine_grid`]), the per-slab blocks four slabs at a time ([`slab_blocks`]), and the top
//! eigenpairs of a symmetric operator by Lanczos iteration ([`lanczos`]). The solver
//! (`crate::solve`) builds the track operator and the stability limit from them.

pub mod kernels;
pub mod lanczos;
pub mod sine_grid;
pub mod slab_blocks;
